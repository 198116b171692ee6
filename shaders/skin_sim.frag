#version 330 core
// skin_sim.frag: one Verlet sub-step of the texel mass-spring grid (docs/DESIGN.md §4.3):
//   D' = D + (1-c)(D - Dprev) + e(E - D) + (dt^2/m) F,  F_i = sum_j k_j((D_j - D_i) - (E_j - E_i))
// Springs (4 structural, 4 shear, 4 flexion two texels apart) join texels of the same chart
// only (chart id > 0, from the maps' coverage). Texels outside every chart follow E.
// The move per sub-step is clamped to u_max_move (half a texel spacing), a safety net: the
// runtime cuts frames finely enough that it stays idle. u_e, u_gamma are per this sub-step:
// the pull toward E integrated over it in closed form (fl_sim_substep_coefficients, issue 7).
uniform sampler2D u_D, u_Dprev, u_E, u_chart;
uniform ivec2 u_size;
uniform float u_e, u_gamma, u_h2m, u_max_move;
uniform float u_k[3];       // structural, shear, flexion
out vec4 o_color;

const ivec2 OFF[12] = ivec2[12](ivec2(1, 0), ivec2(-1, 0), ivec2(0, 1), ivec2(0, -1),
                                ivec2(1, 1), ivec2(-1, 1), ivec2(1, -1), ivec2(-1, -1),
                                ivec2(2, 0), ivec2(-2, 0), ivec2(0, 2), ivec2(0, -2));
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 e4 = texelFetch(u_E, p, 0);
    float id = texelFetch(u_chart, p, 0).r;
    if (id <= 0.0) { o_color = e4; return; }
    vec3 E = e4.rgb;
    vec3 D = texelFetch(u_D, p, 0).rgb;
    vec3 Dp = texelFetch(u_Dprev, p, 0).rgb;
    vec3 F = vec3(0.0);
    for (int j = 0; j < 12; j++) {
        ivec2 q = p + OFF[j];
        if (q.x < 0 || q.y < 0 || q.x >= u_size.x || q.y >= u_size.y) continue;
        if (texelFetch(u_chart, q, 0).r != id) continue;
        vec3 dj = texelFetch(u_D, q, 0).rgb - D;
        vec3 ej = texelFetch(u_E, q, 0).rgb - E;
        F += u_k[j / 4] * (dj - ej);
    }
    vec3 move = u_gamma * (D - Dp);
    move += u_e * (E - D);
    move += u_h2m * F;
    float len = length(move);
    if (len > u_max_move) move *= u_max_move / len;
    o_color = vec4(D + move, e4.a);
}
