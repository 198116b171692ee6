// shadow.glsl: variance shadow map lookup (fl_pass_shadow.c writes the moments). The
// Chebyshev bound p_max = σ²/(σ² + (t − μ)²) is an upper bound on the lit fraction; the
// light-bleeding reduction remaps [u_vsm_bleed, 1] → [0, 1] (fl_vsm_visibility is the same in C).
uniform sampler2D u_shadow;    // RG32F: E[z], E[z²], light depth in [0, 1]
uniform mat4 u_light_vp;       // model → light clip space
#ifndef FL_SHADOW_ON           // compiled in by the face passes (fl_pass_state_defines), a uniform for the rest
uniform int u_shadow_on;       // 0: no shadow pass this frame (lit)
#define FL_SHADOW_ON u_shadow_on
#endif
uniform float u_vsm_min_var, u_vsm_bleed, u_vsm_bias;
float fl_vsm_visibility(vec2 m, float t)
{
    t -= u_vsm_bias;   // a receiver within the bias of the mean is its own occluder (edges at grazing light)
    if (t <= m.x) return 1.0;
    float var = max(m.y - m.x * m.x, u_vsm_min_var);
    float d = t - m.x;
    float p = var / (var + d * d);
    return clamp((p - u_vsm_bleed) / (1.0 - u_vsm_bleed), 0.0, 1.0);
}
float fl_shadow(vec3 pos)
{
    if (FL_SHADOW_ON == 0) return 1.0;
    vec4 c = u_light_vp * vec4(pos, 1.0);
    vec3 s = c.xyz / c.w * 0.5 + 0.5;
    if (any(lessThan(s.xy, vec2(0.0))) || any(greaterThan(s.xy, vec2(1.0)))) return 1.0;
    return fl_vsm_visibility(texture(u_shadow, s.xy).rg, s.z);
}
