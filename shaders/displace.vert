#version 330 core
// displace.vert: moves each vertex by TBN*D, D sampled bilinearly (in float, by hand: the
// hardware filter's 8-bit weights would not match the CPU path) from the final map at the
// deformation UV. The normal follows: D is also sampled at two neighbours' own UVs (one of
// the vertex's triangles), and N turns with that triangle's displaced normal.
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_nrm;
layout(location = 2) in vec4 a_tan;
layout(location = 3) in vec2 a_uv0;
layout(location = 4) in vec2 a_duv;     // deformation UV, v up
layout(location = 5) in float a_deform; // 1 = the maps move this vertex
layout(location = 6) in vec3 a_edge_a;  // neighbour a − this vertex, model space
layout(location = 7) in vec3 a_edge_b;  // neighbour b − this vertex
layout(location = 8) in vec4 a_nb_uv;   // deformation UVs of a (xy) and b (zw)
layout(location = 9) in vec4 a_tan_a;   // the neighbours' own frames: a displacement is often
layout(location = 10) in vec3 a_nrm_a;  // longer than an edge, so a few degrees between frames
layout(location = 11) in vec4 a_tan_b;  // would tilt the displaced edge
layout(location = 12) in vec3 a_nrm_b;
uniform sampler2D u_map;
uniform ivec2 u_size;
uniform mat4 u_mvp;
out vec3 v_pos;     // model space, displaced
out vec3 v_nrm;
out vec2 v_uv;
out vec2 v_duv;     // deformation UV: the texture space of the render passes
#if defined(FL_TEXSPACE) || defined(FL_CHARTS)   // render passes (fl_pass.h): the vertex's chart
layout(location = 13) in float a_chart;
flat out float v_chart;
#endif

vec3 texel(ivec2 i) { return texelFetch(u_map, clamp(i, ivec2(0), u_size - 1), 0).rgb; }
vec3 sample_map(vec2 uv)   // texel (x, y), row 0 on top, sits at u = (x+.5)/W, v = 1 − (y+.5)/H
{
    vec2 p = vec2(uv.x * float(u_size.x) - 0.5, (1.0 - uv.y) * float(u_size.y) - 0.5);
    vec2 f = floor(p);
    vec2 t = p - f;
    ivec2 i = ivec2(f);
    vec3 a = mix(texel(i), texel(i + ivec2(1, 0)), t.x);
    vec3 b = mix(texel(i + ivec2(0, 1)), texel(i + ivec2(1, 1)), t.x);
    return mix(a, b, t.y);
}
vec3 rotate_like(vec3 n, vec3 from, vec3 to)   // rotation taking unit `from` to unit `to`, applied to n
{
    vec3 v = cross(from, to);
    float c = dot(from, to);
    if (c < -0.999) return to;
    return n * c + cross(v, n) + v * (dot(v, n) / (1.0 + c));
}
vec3 frame_apply(vec4 t, vec3 n, vec3 d) { return mat3(t.xyz, t.w * cross(n, t.xyz), n) * d; }
void main()
{
    vec3 T = a_tan.xyz, N = a_nrm;
    vec3 B = a_tan.w * cross(N, T);
    mat3 tbn = mat3(T, B, N);
    vec3 pos = a_pos, nrm = N;
    if (a_deform > 0.5) {
        vec3 d = sample_map(a_duv);
        pos = a_pos + tbn * d;
        vec3 n0 = cross(a_edge_a, a_edge_b);
        if (dot(n0, n0) > 0.0) {
            vec3 ea = a_edge_a + (frame_apply(a_tan_a, a_nrm_a, sample_map(a_nb_uv.xy)) - tbn * d);
            vec3 eb = a_edge_b + (frame_apply(a_tan_b, a_nrm_b, sample_map(a_nb_uv.zw)) - tbn * d);
            vec3 n1 = cross(ea, eb);
            if (dot(n1, n1) > 0.0) nrm = normalize(rotate_like(N, normalize(n0), normalize(n1)));
        }
    }
    v_pos = pos;
    v_nrm = nrm;
    v_uv = a_uv0;
    v_duv = a_duv;
#if defined(FL_TEXSPACE) || defined(FL_CHARTS)
    v_chart = a_chart;
#endif
#ifdef FL_TEXSPACE   // texture-space passes: rasterise at the deformation UV
    gl_Position = vec4(a_duv * 2.0 - 1.0, 0.0, 1.0);
#else
    gl_Position = u_mvp * vec4(pos, 1.0);
#endif
}
