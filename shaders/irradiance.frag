#version 330 core
// irradiance.frag: the face drawn in texture space (FL_TEXSPACE: at the deformation UV).
// Target 0: irradiance from every light (the key's shadowed) times √albedo, the part of the
// albedo applied before scattering (d'Eon & Luebke; final.frag applies the other √). A: this
// texel's chart (0, as cleared: off the surface), what scatter_blur.frag's taps test. Target 1: the stretch, mm on the surface per texel along u
// and v (the blur's step), the chart id (the blur stays inside one chart) and coverage.
#include "lights.glsl"
#include "shadow.glsl"
#include "skin_surface.glsl"
#include "skin.glsl"
#ifdef FL_VISIBLE   // the CPU path (fl_pass_visible.c): the texel's point from the texture-space visibility buffer
#include "visible.glsl"
#else
in vec3 v_pos;
in vec3 v_nrm;
in vec2 v_uv;
in vec2 v_duv;
in vec4 v_tan;
in vec4 v_tan0;
flat in float v_chart;
#endif
uniform sampler2D u_color;
uniform float u_mm_per_unit;
layout(location = 0) out vec4 o_irradiance;
layout(location = 1) out vec4 o_stretch;
void main()
{
#ifdef FL_VISIBLE
    fl_visible_point();
    vec3 dx = fl_dpos[0], dy = fl_dpos[1];
#else
    vec3 dx = dFdx(v_pos), dy = dFdy(v_pos);
#endif
#ifdef FL_IRR_STATIC   // fl_pass_irradiance.c's C path: what never changes at a texel (its triangle, the textures' samples)
    {
    vec3 albedo = fl_from_srgb(FL_UV0_TEX(u_color, v_uv).rgb);
#if FL_IRR_STATIC == 1
    o_irradiance = vec4(sqrt(albedo), float(fl_tri + 1));
    o_stretch = vec4(FL_UV0_TEX(u_normal_map, v_uv).xyz * 2.0 - 1.0, v_chart);
#else
    o_irradiance = vec4(FL_DUV_TEX(u_wrinkle_compress, v_duv).xyz * 2.0 - 1.0, 0.0);
    o_stretch = vec4(FL_DUV_TEX(u_wrinkle_stretch, v_duv).xyz * 2.0 - 1.0, 0.0);
#endif
    return;
    }
#endif
    vec3 n = fl_surface_normal(normalize(v_nrm), v_tan0.xyz, v_tan0.w, v_uv, v_tan.xyz, v_tan.w, v_duv);
    vec3 albedo = fl_from_srgb(FL_UV0_TEX(u_color, v_uv).rgb);
    o_irradiance = vec4(fl_irradiance(n, fl_shadow(v_pos)) * sqrt(albedo), v_chart);
    o_stretch = vec4(length(dx) * u_mm_per_unit, length(dy) * u_mm_per_unit, v_chart, 1.0);
}
