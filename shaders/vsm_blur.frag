#version 330 core
// vsm_blur.frag: one direction of the separable Gaussian over the shadow moments (a filtered
// VSM gives soft shadow edges; moments blur linearly, depths would not).
uniform sampler2D u_src;
uniform ivec2 u_dir;        // (1, 0) or (0, 1)
uniform int u_radius;       // taps each side (≤ 63)
uniform float u_weight[64]; // tap |k|'s Gaussian weight, normalised over the 2r + 1 taps (fl_pass_shadow.c)
out vec2 o_moments;
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy), size = textureSize(u_src, 0);
    vec2 sum = vec2(0.0);
    for (int k = -u_radius; k <= u_radius; k++)
        sum += u_weight[abs(k)] * texelFetch(u_src, clamp(p + k * u_dir, ivec2(0), size - 1), 0).rg;
    o_moments = sum;
}
