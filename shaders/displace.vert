#version 330 core
// displace.vert: moves each vertex by TBN*D, D sampled bilinearly (in float, by hand: the
// hardware filter's 8-bit weights would not match the CPU path) from the final map at the
// deformation UV; the normal is N rotated as the displaced surface's tangent plane turns,
// from finite differences of the map one texel either side and the vertex's dP/dtexel.
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_nrm;
layout(location = 2) in vec4 a_tan;
layout(location = 3) in vec2 a_uv0;
layout(location = 4) in vec2 a_duv;     // deformation UV, v up
layout(location = 5) in float a_deform; // 1 = the maps move this vertex
layout(location = 6) in vec3 a_dpdx;    // dP/d(texel x), model units
layout(location = 7) in vec3 a_dpdy;    // dP/d(texel y), y = row, downward in v
uniform sampler2D u_map;
uniform sampler2D u_chart;  // chart id per texel (R32F): differences stay inside the vertex's chart
uniform ivec2 u_size;
uniform mat4 u_mvp;
out vec3 v_pos;     // model space, displaced
out vec3 v_nrm;
out vec2 v_uv;

vec3 texel(ivec2 i) { return texelFetch(u_map, clamp(i, ivec2(0), u_size - 1), 0).rgb; }
vec3 bilinear(vec2 p)
{
    vec2 f = floor(p);
    vec2 t = p - f;
    ivec2 i = ivec2(f);
    vec3 a = mix(texel(i), texel(i + ivec2(1, 0)), t.x);
    vec3 b = mix(texel(i + ivec2(0, 1)), texel(i + ivec2(1, 1)), t.x);
    return mix(a, b, t.y);
}
float chart_at(vec2 p) { return texelFetch(u_chart, clamp(ivec2(floor(p + 0.5)), ivec2(0), u_size - 1), 0).r; }
// d/dp of the map along `e` (one texel), central where both neighbours share the chart,
// one-sided where only one does, 0 where neither (a chart one texel wide).
vec3 difference(vec2 p, vec2 e, float id)
{
    bool fwd = chart_at(p + e) == id, bwd = chart_at(p - e) == id;
    if (fwd && bwd) return 0.5 * (bilinear(p + e) - bilinear(p - e));
    if (fwd) return bilinear(p + e) - bilinear(p);
    if (bwd) return bilinear(p) - bilinear(p - e);
    return vec3(0.0);
}
vec3 rotate_like(vec3 n, vec3 from, vec3 to)   // rotation taking unit `from` to unit `to`, applied to n
{
    vec3 v = cross(from, to);
    float c = dot(from, to);
    if (c < -0.999) return to;
    return n * c + cross(v, n) + v * (dot(v, n) / (1.0 + c));
}
void main()
{
    vec3 T = a_tan.xyz, N = a_nrm;
    vec3 B = a_tan.w * cross(N, T);
    mat3 tbn = mat3(T, B, N);
    vec2 p = vec2(a_duv.x * float(u_size.x) - 0.5, (1.0 - a_duv.y) * float(u_size.y) - 0.5);
    vec3 pos = a_pos, nrm = N;
    if (a_deform > 0.5) {
        pos = a_pos + tbn * bilinear(p);
        vec3 n0 = cross(a_dpdx, a_dpdy);
        if (dot(n0, n0) > 0.0) {
            float id = chart_at(p);
            vec3 ddx = difference(p, vec2(1.0, 0.0), id);
            vec3 ddy = difference(p, vec2(0.0, 1.0), id);
            vec3 n1 = cross(a_dpdx + tbn * ddx, a_dpdy + tbn * ddy);
            if (dot(n1, n1) > 0.0) nrm = normalize(rotate_like(N, normalize(n0), normalize(n1)));
        }
    }
    v_pos = pos;
    v_nrm = nrm;
    v_uv = a_uv0;
    gl_Position = u_mvp * vec4(pos, 1.0);
}
