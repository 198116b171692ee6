#version 330 core
// vsm_blur.frag: one direction of the separable Gaussian over the shadow moments (a filtered
// VSM gives soft shadow edges; moments blur linearly, depths would not).
uniform sampler2D u_src;
uniform ivec2 u_dir;        // (1, 0) or (0, 1)
// FL_VSM_RADIUS: taps each side; FL_VSM_WEIGHTS: tap |k|'s Gaussian weight, normalised over the
// 2r + 1 taps; both compiled in (fl_pass_shadow.c), so the loop is unrolled, the weights constants.
const float w[FL_VSM_RADIUS + 1] = float[](FL_VSM_WEIGHTS);
out vec2 o_moments;
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy), size = textureSize(u_src, 0);
    vec2 sum = vec2(0.0);
    for (int k = -FL_VSM_RADIUS; k <= FL_VSM_RADIUS; k++)
        sum += w[abs(k)] * texelFetch(u_src, clamp(p + k * u_dir, ivec2(0), size - 1), 0).rg;
    o_moments = sum;
}
