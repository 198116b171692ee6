#version 330 core
// scatter_blur.frag: one direction of one Gaussian of the skin profile (fl_pass_scatter.c;
// fl_scatter_cpu is the same in C). The Gaussian's variance u_var is in mm²: its sigma
// in texels comes from the stretch (mm per texel) at this texel. Taps stay inside this
// texel's chart and on the surface; the weights are renormalised over those, so a chart
// border neither darkens nor takes light from another chart. Which texels those are is in
// u_src's A: the chart id on the surface, else 0 (irradiance.frag writes it, each step passes
// it on; fl_pass_scatter.c clears its targets), so a tap is one fetch. The vertical step also
// adds u_weight × the result to the running sum (u_acc → target 1).
uniform sampler2D u_src, u_stretch, u_acc;
uniform ivec2 u_dir;
uniform float u_var;
uniform vec3 u_weight;
uniform int u_accumulate;   // 0: horizontal step (target 1 unused); 1: add into u_acc; 2: start the sum
layout(location = 0) out vec4 o_color;
layout(location = 1) out vec4 o_acc;
const int FL_SCATTER_TAPS = 16;   // each side; a wider Gaussian is sampled with a stride
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy), size = textureSize(u_src, 0);
    vec4 st = texelFetch(u_stretch, p, 0);
    vec4 prev = u_accumulate == 1 ? texelFetch(u_acc, p, 0) : vec4(0.0);
    if (st.a < 0.5) { o_color = vec4(0.0); o_acc = prev; return; }
    float mm = u_dir.x == 1 ? st.r : st.g;
    float sigma = clamp(sqrt(u_var) / max(mm, 1e-6), 1e-3, 64.0);
    int stride = int(ceil(3.0 * sigma / float(FL_SCATTER_TAPS)));
    int taps = min(FL_SCATTER_TAPS, int(ceil(3.5 * sigma / float(stride))));   // out to 3.5 σ
    vec3 sum = vec3(0.0);
    float wsum = 0.0;
    for (int k = -taps; k <= taps; k++) {
        ivec2 q = p + k * stride * u_dir;
        if (q.x < 0 || q.y < 0 || q.x >= size.x || q.y >= size.y) continue;
        vec4 c = texelFetch(u_src, q, 0);
        if (c.a != st.b) continue;   // (st.b ≥ 1: off the surface never matches)
        float x = float(k * stride);
        float w = exp(-0.5 * x * x / (sigma * sigma));
        sum += w * c.rgb;
        wsum += w;
    }
    vec3 r = sum / wsum;
    o_color = vec4(r, st.b);
    o_acc = vec4(prev.rgb + u_weight * r, 1.0);
}
