#version 330 core
// vsm_blur.frag: one direction of the separable Gaussian over the shadow moments (a filtered
// VSM gives soft shadow edges; moments blur linearly, depths would not).
uniform sampler2D u_src;
uniform ivec2 u_dir;        // (1, 0) or (0, 1)
uniform int u_radius;       // taps each side
uniform float u_sigma;      // texels
out vec2 o_moments;
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy), size = textureSize(u_src, 0);
    vec2 sum = vec2(0.0);
    float wsum = 0.0;
    for (int k = -u_radius; k <= u_radius; k++) {
        float w = exp(-0.5 * float(k * k) / (u_sigma * u_sigma));
        sum += w * texelFetch(u_src, clamp(p + k * u_dir, ivec2(0), size - 1), 0).rg;
        wsum += w;
    }
    o_moments = sum / wsum;
}
