#version 330 core
// final.frag: the composition (fl_pass_final.c). Diffuse from the blurred irradiance when
// the scatter pass ran (albedo split √a before and after the scatter), else from the
// lights directly; two-lobe skin specular per light (the key's shadowed); filmic tone
// mapping; sRGB out. Model space throughout.
#include "lights.glsl"
#include "shadow.glsl"
#include "skin_surface.glsl"
#include "skin.glsl"
in vec3 v_pos;
in vec3 v_nrm;
in vec2 v_uv;
in vec2 v_duv;
uniform sampler2D u_color;
uniform sampler2D u_scatter;   // premultiplied by coverage (A); texture space = deformation UV
uniform int u_scatter_on, u_debug;
uniform vec3 u_tint;
uniform vec2 u_rough;
uniform float u_lobe_mix, u_rho_s, u_f0, u_exposure;
out vec4 o_color;
void main()
{
    vec3 v = normalize(u_eye - v_pos);
    vec3 ng = normalize(v_nrm);
    if (dot(ng, v) < 0.0) ng = -ng;   // back faces of open meshes
    vec3 n = fl_surface_normal(ng, vec3(0.0), 1.0, v_uv, vec3(0.0), 1.0, v_duv);   // wt-9s: pass v_tan0, v_tan
    if (dot(n, v) < 0.0) n = normalize(n - 1.01 * dot(n, v) * v);
    vec3 albedo = fl_from_srgb(texture(u_color, vec2(v_uv.x, 1.0 - v_uv.y)).rgb) * u_tint;
    float vis = fl_shadow(v_pos);
    vec3 diffuse = albedo * fl_irradiance(n, vis);
    vec4 sc = u_scatter_on != 0 ? texture(u_scatter, v_duv) : vec4(0.0);   // rasterised at v_duv (FL_TEXSPACE)
    if (sc.a > 0.01)   // the scatter texture covers this point: E·√a blurred, times √a
        diffuse = mix(diffuse, sc.rgb / sc.a * sqrt(albedo), smoothstep(0.01, 0.5, sc.a));
    vec3 spec = vec3(0.0);
    for (int i = 0; i < 3; i++)
        spec += u_light_rgb[i] * (i == 0 ? vis : 1.0) *
                fl_skin_specular(n, u_light_dir[i], v, u_rough, u_lobe_mix, u_rho_s, u_f0);
    vec3 c = fl_to_srgb(fl_filmic((diffuse + spec) * u_exposure));
    if (u_debug == 1) c = fl_wrinkle_debug(v_duv);
    else if (u_debug == 2) c = fl_to_srgb(fl_filmic(sc.a > 0.01 ? sc.rgb / sc.a : fl_irradiance(n, vis)));
    else if (u_debug == 3) c = vec3(vis);
    else if (u_debug == 4) c = n * 0.5 + 0.5;
    o_color = vec4(c, 1.0);
}
