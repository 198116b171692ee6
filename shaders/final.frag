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
in vec4 v_tan;
in vec4 v_tan0;
flat in float v_chart;         // FL_CHARTS: this point's chart (fl_pass_irradiance.c)
uniform sampler2D u_color;
uniform sampler2D u_scatter;   // texture space = deformation UV, rasterised at v_duv (FL_TEXSPACE)
uniform sampler2D u_stretch;   // B = chart id, A = coverage of each texel
uniform sampler2D u_irradiance;   // the scatter's input (texture space, unblurred)
// FL_SCATTER_ON (0/1) and FL_DEBUG (fl_debug_view) are compiled in (fl_pass_face_variant)
uniform vec3 u_tint;
uniform vec2 u_rough;
uniform float u_lobe_mix, u_rho_s, u_f0, u_exposure;
uniform vec4 u_albedo_override;   // issue 11: a model's own part (eye, teeth, …): its colour instead of the texture
out vec4 o_color;
// The blurred irradiance at uv (xyz of the result) and the unblurred one there (*e), read
// bilinearly over the texels of this point's own chart only: a texel of another chart packed
// beside it, or off the surface, is left out and the weights renormalised, so chart borders
// show no line. w = 0: no texel of the chart is near.
vec4 fl_scatter_at(vec2 uv, out vec3 e)
{
    ivec2 size = textureSize(u_scatter, 0);
    vec2 p = uv * vec2(size) - 0.5;
    ivec2 i0 = ivec2(floor(p));
    vec2 t = p - floor(p);
    vec3 sum = vec3(0.0), esum = vec3(0.0);
    float wsum = 0.0;
    for (int r = 0; r < 2; r++) {   // 2×2 bilinear, then the 4×4 around it if none is usable
        int lo = r == 0 ? 0 : -1, hi = r == 0 ? 1 : 2;
        for (int j = lo; j <= hi; j++)
            for (int i = lo; i <= hi; i++) {
                ivec2 q = clamp(i0 + ivec2(i, j), ivec2(0), size - 1);
                vec4 s = texelFetch(u_stretch, q, 0);
                if (s.a < 0.5 || s.b != v_chart) continue;
                float w = r == 0 ? (i == 1 ? t.x : 1.0 - t.x) * (j == 1 ? t.y : 1.0 - t.y) + 1e-4 : 1.0;
                sum += w * texelFetch(u_scatter, q, 0).rgb;
                esum += w * texelFetch(u_irradiance, q, 0).rgb;
                wsum += w;
            }
        if (wsum > 0.0) { e = esum / wsum; return vec4(sum / wsum, 1.0); }
    }
    e = vec3(0.0);
    return vec4(0.0);
}
void main()
{
    vec3 v = normalize(u_eye - v_pos);
    vec3 ng = normalize(v_nrm);
    bool back = dot(ng, v) < 0.0;     // the inside of an open mesh (eyelid slits, mouth):
    if (back) ng = -ng;               // lit as seen; its texture-space irradiance is the outside's
    vec3 n = fl_surface_normal(ng, v_tan0.xyz, v_tan0.w, v_uv, v_tan.xyz, v_tan.w, v_duv);
    if (dot(n, v) < 0.0) n = normalize(n - 1.01 * dot(n, v) * v);
    vec3 albedo = fl_from_srgb(mix(texture(u_color, vec2(v_uv.x, 1.0 - v_uv.y)).rgb, u_albedo_override.rgb,
                                   u_albedo_override.a)) * u_tint;
    float vis = fl_shadow(v_pos);
    vec3 diffuse = albedo * fl_irradiance(n, vis);
    vec3 e_tex;
    vec4 sc = vec4(0.0);
#if FL_SCATTER_ON
    if (!back) sc = fl_scatter_at(v_duv, e_tex);
#endif
    if (sc.a > 0.0) {   // E·√a blurred, times √a; where the texels nearby are another surface
        // (a fold or a lid thinner than a texel) the direct light stands in
        vec3 e_here = fl_irradiance(n, vis) * sqrt(albedo);
        float off = length(e_tex - e_here) / (length(e_here) + 0.05);
        diffuse = mix(diffuse, sc.rgb * sqrt(albedo), 1.0 - smoothstep(0.25, 0.6, off));
    }
    vec3 spec = vec3(0.0);
    for (int i = 0; i < 3; i++)
        spec += u_light_rgb[i] * (i == 0 ? vis : 1.0) *
                fl_skin_specular(n, u_light_dir[i], v, u_rough, u_lobe_mix, u_rho_s, u_f0);
    vec3 c = fl_to_srgb(fl_filmic((diffuse + spec) * u_exposure));
#if FL_DEBUG == 1
    c = fl_wrinkle_debug(v_duv);
#elif FL_DEBUG == 2
    c = fl_to_srgb(fl_filmic(sc.a > 0.0 ? sc.rgb : fl_irradiance(n, vis)));
#elif FL_DEBUG == 3
    c = vec3(vis);
#elif FL_DEBUG == 4
    c = n * 0.5 + 0.5;
#endif
    o_color = vec4(c, 1.0);
}
