// skin_shade.glsl: the composition's shading of one surface point (final.frag draws it per
// fragment, final_visible.frag per pixel of the visibility buffer). Diffuse from the blurred
// irradiance when the scatter pass ran (albedo split √a before and after the scatter), else
// from the lights directly; two-lobe skin specular per light (the key's shadowed); filmic tone
// mapping; sRGB out. Model space throughout. Needs lights.glsl, shadow.glsl, skin_surface.glsl
// and skin.glsl before it; FL_SCATTER_ON (0/1) and FL_DEBUG (fl_debug_view) compiled in.
uniform sampler2D u_color;
uniform sampler2D u_scatter;   // texture space = deformation UV, rasterised at v_duv (FL_TEXSPACE)
uniform sampler2D u_stretch;   // B = chart id, A = coverage of each texel
uniform sampler2D u_irradiance;   // the scatter's input (texture space, unblurred)
uniform float u_exposure;
struct fl_material {
    vec3 tint;
    vec2 rough;
    float lobe_mix, rho_s, f0;
    vec4 albedo_override;   // issue 11: a model's own part (eye, teeth, …): its colour instead of the texture
    bool scatter;           // takes the blurred irradiance (FL_SCATTER_ON: the pass ran)
};
// The blurred irradiance at uv (xyz of the result) and the unblurred one there (*e), read
// bilinearly over the texels of this point's own chart only: a texel of another chart packed
// beside it, or off the surface, is left out and the weights renormalised, so chart borders
// show no line. w = 0: no texel of the chart is near.
vec4 fl_scatter_at(vec2 uv, float chart, out vec3 e)
{
    ivec2 size = textureSize(u_scatter, 0);
    vec2 p = uv * vec2(size) - 0.5;
    ivec2 i0 = ivec2(floor(p));
    vec2 t = p - floor(p);
    vec3 sum = vec3(0.0), esum = vec3(0.0);
    float wsum = 0.0;
    for (int j = 0; j <= 1; j++)   // 2×2 bilinear
        for (int i = 0; i <= 1; i++) {
            ivec2 q = clamp(i0 + ivec2(i, j), ivec2(0), size - 1);
            vec4 s = texelFetch(u_stretch, q, 0);
            if (s.a < 0.5 || s.b != chart) continue;
            float w = (i == 1 ? t.x : 1.0 - t.x) * (j == 1 ? t.y : 1.0 - t.y) + 1e-4;
            sum += w * texelFetch(u_scatter, q, 0).rgb;
            esum += w * texelFetch(u_irradiance, q, 0).rgb;
            wsum += w;
        }
    // none usable: the 4×4 around it, equal weights, in a loop whose count is 0 where the 2×2 gave a
    // value (llvmpipe leaves a loop once no pixel of its block is in it; both as one loop over two
    // rings cost ~10% more of the composition's shading at quality 3, for the same pixels)
    int taps = wsum > 0.0 ? 0 : 16;
    for (int k = 0; k < taps; k++) {
        ivec2 q = clamp(i0 + ivec2(k % 4 - 1, k / 4 - 1), ivec2(0), size - 1);
        vec4 s = texelFetch(u_stretch, q, 0);
        if (s.a < 0.5 || s.b != chart) continue;
        sum += texelFetch(u_scatter, q, 0).rgb;
        esum += texelFetch(u_irradiance, q, 0).rgb;
        wsum += 1.0;
    }
    if (wsum > 0.0) { e = esum / wsum; return vec4(sum / wsum, 1.0); }
    e = vec3(0.0);
    return vec4(0.0);
}
// The colour (sRGB) of the point at pos with the interpolated normal nrm, TEXCOORD_0 uv and its
// frame t0, the deformation UV duv and its frame t, in chart `chart`, of material m.
vec3 fl_shade(vec3 pos, vec3 nrm, vec2 uv, vec4 t0, vec2 duv, vec4 t, float chart, fl_material m)
{
    vec3 v = normalize(u_eye - pos);
    vec3 ng = normalize(nrm);
    bool back = dot(ng, v) < 0.0;     // the inside of an open mesh (eyelid slits, mouth):
    if (back) ng = -ng;               // lit as seen; its texture-space irradiance is the outside's
    vec3 n = fl_surface_normal(ng, t0.xyz, t0.w, uv, t.xyz, t.w, duv);
    if (dot(n, v) < 0.0) n = normalize(n - 1.01 * dot(n, v) * v);
    vec3 albedo = fl_from_srgb(mix(FL_UV0_TEX(u_color, uv).rgb, m.albedo_override.rgb, m.albedo_override.a)) * m.tint;
    float vis = fl_shadow(pos);
    vec3 diffuse = albedo * fl_irradiance(n, vis);
    vec3 e_tex;
    vec4 sc = vec4(0.0);
#if FL_SCATTER_ON
    if (!back && m.scatter) sc = fl_scatter_at(duv, chart, e_tex);
#endif
    if (sc.a > 0.0) {   // E·√a blurred, times √a; where the texels nearby are another surface
        // (a fold or a lid thinner than a texel) the direct light stands in
        vec3 e_here = fl_irradiance(n, vis) * sqrt(albedo);
        float off = length(e_tex - e_here) / (length(e_here) + 0.05);
        diffuse = mix(diffuse, sc.rgb * sqrt(albedo), 1.0 - smoothstep(0.25, 0.6, off));
    }
    vec3 spec = vec3(0.0);
    for (int i = 0; i < 3; i++)
        spec += u_light_rgb[i] * (i == 0 ? vis : 1.0) * fl_skin_specular(n, u_light_dir[i], v, m.rough, m.lobe_mix, m.rho_s, m.f0);
    vec3 c = fl_to_srgb(fl_filmic((diffuse + spec) * u_exposure));
#if FL_DEBUG == 1
    c = fl_wrinkle_debug(duv);
#elif FL_DEBUG == 2
    c = fl_to_srgb(fl_filmic(sc.a > 0.0 ? sc.rgb : fl_irradiance(n, vis)));
#elif FL_DEBUG == 3
    c = vec3(vis);
#elif FL_DEBUG == 4
    c = n * 0.5 + 0.5;
#endif
    return c;
}
