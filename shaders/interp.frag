#version 330 core
// interp.frag: E(t) = c0*K0 + c1*K1 + c2*K2 + c3*K3 between key expression maps (eq. 8);
// the coefficients (linear, hermite, catmull-rom) come from fl_interp_coefficients.
uniform sampler2D u_key0, u_key1, u_key2, u_key3;
uniform float u_c[4];
out vec4 o_color;
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 k0 = texelFetch(u_key0, p, 0), k1 = texelFetch(u_key1, p, 0);
    vec4 k2 = texelFetch(u_key2, p, 0), k3 = texelFetch(u_key3, p, 0);
    vec3 e = u_c[0] * k0.rgb;
    e += u_c[1] * k1.rgb;
    e += u_c[2] * k2.rgb;
    e += u_c[3] * k3.rgb;
    o_color = vec4(e, max(max(k0.a, k1.a), max(k2.a, k3.a)));
}
