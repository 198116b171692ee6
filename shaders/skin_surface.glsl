// skin_surface.glsl: the shading normal (fl_pass_surface.c binds its inputs through
// fl_pass_surface_uniforms). fl_surface_normal gets the interpolated displaced normal n, the
// TEXCOORD_0 frame (t0, w0: _TANGENT0 in atlas packages) and UV, the TANGENT frame (t, w) and
// the deformation UV; it applies the model's tangent-space normal map (OpenGL +Y, on
// TEXCOORD_0), then blends the wrinkle maps (deformation UV, TANGENT frame) by the compression
// s of the final map (fl_wrinkle.c): s > 0 the compressed map, s < 0 the stretched one, by
// clamp(gain·s, −1, 1). Tangents are made ⟂ to the displaced n here (Gram-Schmidt), so the
// frames follow the deformation with the normal. Called by final.frag and irradiance.frag.
uniform int u_quality;
uniform sampler2D u_normal_map, u_wrinkle_compress, u_wrinkle_stretch, u_wrinkle_s;
uniform float u_wrinkle_gain;
#ifndef FL_SURFACE_FLAGS       // 1 normal map, 2 compressed wrinkles, 4 stretched wrinkles, 8 s computed
uniform int u_surface_flags;   // (compiled in by the face passes: fl_pass_state_defines)
#define FL_SURFACE_FLAGS u_surface_flags
#endif

vec2 fl_tex_st(vec2 uv) { return vec2(uv.x, 1.0 - uv.y); }   // v up → texture t (row 0 on top)
// A lookup at TEXCOORD_0 (FL_UV0_TEX) or at the deformation UV (FL_DUV_TEX). FL_GRADS: the
// visibility composition (final_visible.frag) has no triangle to take derivatives over and
// sets them itself (texture coordinates per pixel along x and y: fl_grad_uv0, fl_grad_duv).
#ifdef FL_GRADS
vec2 fl_grad_uv0[2], fl_grad_duv[2];
#define FL_UV0_TEX(s, uv) textureGrad(s, fl_tex_st(uv), fl_grad_uv0[0], fl_grad_uv0[1])
#define FL_DUV_TEX(s, uv) textureGrad(s, fl_tex_st(uv), fl_grad_duv[0], fl_grad_duv[1])
#else
#define FL_UV0_TEX(s, uv) texture(s, fl_tex_st(uv))
#define FL_DUV_TEX(s, uv) texture(s, fl_tex_st(uv))
#endif
// the tangent-space normal ts in the frame (t made ⟂ n, B = w·(n × T), n)
vec3 fl_in_frame(vec3 n, vec3 t, float w, vec3 ts)
{
    vec3 T = t - n * dot(n, t);
    float l = length(T);
    if (l < 1e-6) return n;
    T /= l;
    return normalize(T * ts.x + w * cross(n, T) * ts.y + n * ts.z);
}
float fl_wrinkle_factor(vec2 duv)
{
    if ((FL_SURFACE_FLAGS & 8) == 0) return 0.0;
    return clamp(u_wrinkle_gain * FL_DUV_TEX(u_wrinkle_s, duv).r, -1.0, 1.0);
}
vec3 fl_surface_normal(vec3 n, vec3 t0, float w0, vec2 uv0, vec3 t, float w, vec2 duv)
{
    n = normalize(n);
    if ((FL_SURFACE_FLAGS & 1) != 0) n = fl_in_frame(n, t0, w0, FL_UV0_TEX(u_normal_map, uv0).xyz * 2.0 - 1.0);
    if ((FL_SURFACE_FLAGS & 6) != 0) {
        float s = fl_wrinkle_factor(duv);
        vec3 m = vec3(0.0, 0.0, 1.0);
        if (s > 0.0 && (FL_SURFACE_FLAGS & 2) != 0) m = mix(m, FL_DUV_TEX(u_wrinkle_compress, duv).xyz * 2.0 - 1.0, s);
        if (s < 0.0 && (FL_SURFACE_FLAGS & 4) != 0) m = mix(m, FL_DUV_TEX(u_wrinkle_stretch, duv).xyz * 2.0 - 1.0, -s);
        n = fl_in_frame(n, t, w, normalize(m));
    }
    return n;
}
// The wrinkle debug view (paper fig. 15): red compressed (s > 0), blue stretched, grey 0.
vec3 fl_wrinkle_debug(vec2 duv)
{
    float s = fl_wrinkle_factor(duv);
    return s > 0.0 ? mix(vec3(0.5), vec3(1.0, 0.1, 0.05), s) : mix(vec3(0.5), vec3(0.05, 0.2, 1.0), -s);
}
