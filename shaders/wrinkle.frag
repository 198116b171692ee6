#version 330 core
// wrinkle.frag: the skin's compression per texel of the final map (fl_wrinkle.c, the CPU
// reference, has the same arithmetic): s = −(∂D_T/∂u + ∂D_B/∂v)/2 per unit surface length;
// central differences inside the texel's chart, one-sided at its border, 0 outside charts.
uniform sampler2D u_D, u_chart;
uniform ivec2 u_size;
uniform float u_inv_spacing;   // texels per model unit
out vec4 o_s;

float chart_at(ivec2 p)
{
    if (any(lessThan(p, ivec2(0))) || any(greaterThanEqual(p, u_size))) return -1.0;
    return texelFetch(u_chart, p, 0).r;
}
float diff(ivec2 p, ivec2 step, int c, float id)
{
    bool hasp = chart_at(p + step) == id, hasm = chart_at(p - step) == id;
    float vp = hasp ? texelFetch(u_D, p + step, 0)[c] : 0.0;
    float vm = hasm ? texelFetch(u_D, p - step, 0)[c] : 0.0;
    float o = texelFetch(u_D, p, 0)[c];
    if (hasp && hasm) return (vp - vm) * 0.5;
    if (hasp) return vp - o;
    if (hasm) return o - vm;
    return 0.0;
}
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy);
    float id = texelFetch(u_chart, p, 0).r;
    float s = 0.0;
    if (id > 0.0) {
        float dTdu = diff(p, ivec2(1, 0), 0, id), dBdv = -diff(p, ivec2(0, 1), 1, id);
        s = -(dTdu + dBdv) * 0.5 * u_inv_spacing;
    }
    o_s = vec4(s, 0.0, 0.0, 1.0);
}
