#version 330 core
// final_visible.frag: the composition shaded once per covered pixel (fl_pass_visible.c): the
// point from the visibility buffer (visible.glsl), shaded by fl_shade (skin_shade.glsl) with
// its slot's material. FL_DIRECT: drawn straight into the application's framebuffer over the
// visibility buffer's boxes with its depth (u_depth), depth-tested as visible_copy.frag's copy is.
#include "lights.glsl"
#include "shadow.glsl"
#include "skin_surface.glsl"
#include "skin.glsl"
#include "skin_shade.glsl"
#include "visible.glsl"
uniform vec4 u_mat[3 * FL_SLOTS];   // per slot: (tint, ±f0: − = no scatter), (roughness ×2, lobe mix, ρs), albedo override
out vec4 o_color;
#if FL_DIRECT
uniform sampler2D u_depth;
#endif
void main()
{
#if FL_DIRECT   // no surface: d = 1, which GL_LESS never passes (a discard here doubles llvmpipe's cost)
    gl_FragDepth = texelFetch(u_depth, ivec2(gl_FragCoord.xy), 0).r;
#endif
    fl_visible_point();
    vec4 m0 = u_mat[3 * fl_slot], m1 = u_mat[3 * fl_slot + 1];
    fl_material m = fl_material(m0.rgb, m1.xy, m1.z, m1.w, abs(m0.w), u_mat[3 * fl_slot + 2], m0.w > 0.0);
    o_color = vec4(fl_shade(v_pos, v_nrm, v_uv, v_tan0, v_duv, v_tan, v_chart, m), 1.0);
}
