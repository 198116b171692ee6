#version 330 core
// displace.vert: moves each vertex by TBN*D, D sampled bilinearly (in float, by hand: the
// hardware filter's 8-bit weights would not match the CPU path) from the final map at the
// deformation UV. The normal follows the displaced surface: every corner of the vertex's
// ring of triangles (u_ring) is displaced the same way from the vertex table (u_verts), and N
// turns by the rotation taking the ring's area-weighted normal at rest to the displaced one.
// A model's own eyeballs then turn rigidly with the gaze (u_eye_turn).
invariant gl_Position;   // the composition's depth pre-pass draws it with another fragment shader
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_nrm;
layout(location = 2) in vec4 a_tan;
layout(location = 3) in vec2 a_uv0;
layout(location = 4) in vec2 a_duv;     // deformation UV, v up
layout(location = 5) in float a_deform; // 1 = the maps move this vertex
layout(location = 6) in vec2 a_ring;    // first ring entry, entry count (exact in float below 2^24)
layout(location = 7) in vec4 a_tan0;    // the TEXCOORD_0 frame (normal maps), w = handedness
layout(location = 8) in float a_eye;    // a model's own eyeball: 1 the subject's right, 2 left, 0 none
uniform sampler2D u_map;
uniform ivec2 u_size;
uniform sampler2D u_verts;   // 4 texels per vertex: (P, deform), (duv, 0, 0), T (xyzw), (N, 0) of the displacement
                             // frame (_DTANGENT/_DNORMAL, else TANGENT/NORMAL); rows of 1024
uniform sampler2D u_ring;    // 1 texel per entry: corners (c, a, b), c = the vertex's own copy
uniform mat4 u_mvp;
uniform int u_eye_on;        // 1: turn the own eyeballs by u_eye_turn (fl_eye_turn.c is the CPU side)
uniform mat4 u_eye_turn[2];  // right, left: the rigid gaze turn about each eyeball's centre
out vec3 v_pos;     // model space, displaced
out vec3 v_nrm;
out vec2 v_uv;
out vec2 v_duv;     // deformation UV: the texture space of the render passes
out vec4 v_tan;     // TANGENT (deformation frame)
out vec4 v_tan0;    // TEXCOORD_0 frame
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
vec4 table(sampler2D s, int i) { return texelFetch(s, ivec2(i % 1024, i / 1024), 0); }
vec3 rest_vertex(int i) { return table(u_verts, 4 * i).xyz; }
vec3 displaced_vertex(int i)
{
    vec4 p = table(u_verts, 4 * i);
    if (!(p.w > 0.5)) return p.xyz;
    vec4 t = table(u_verts, 4 * i + 2);
    vec3 n = table(u_verts, 4 * i + 3).xyz;
    return p.xyz + mat3(t.xyz, t.w * cross(n, t.xyz), n) * sample_map(table(u_verts, 4 * i + 1).xy);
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
    vec3 N = a_nrm;   // the shading normal: it turns with the displaced ring
    vec3 pos = a_pos, nrm = N;
    if (a_deform > 0.5) {
        pos = displaced_vertex(gl_VertexID);   // in the displacement frame (the table's), not a_tan/a_nrm
        vec3 n0 = vec3(0.0), n1 = vec3(0.0);
        int first = int(a_ring.x), count = int(a_ring.y);
        for (int e = first; e < first + count; e++) {
            ivec3 c = ivec3(table(u_ring, e).xyz);
            vec3 r0 = rest_vertex(c.x), ra = rest_vertex(c.y), rb = rest_vertex(c.z);
            vec3 d0 = c.x == gl_VertexID ? pos : displaced_vertex(c.x);
            n0 += cross(ra - r0, rb - r0);
            n1 += cross(displaced_vertex(c.y) - d0, displaced_vertex(c.z) - d0);
        }
        if (dot(n0, n0) > 0.0 && dot(n1, n1) > 0.0) nrm = normalize(rotate_like(N, normalize(n0), normalize(n1)));
    }
    if (u_eye_on == 1 && a_eye > 0.5) {
        mat4 M = u_eye_turn[a_eye > 1.5 ? 1 : 0];
        pos = (M * vec4(pos, 1.0)).xyz;
        nrm = mat3(M) * nrm;
    }
    v_pos = pos;
    v_nrm = nrm;
    v_uv = a_uv0;
    v_duv = a_duv;
    v_tan = a_tan;
    v_tan0 = a_tan0;
#if defined(FL_TEXSPACE) || defined(FL_CHARTS)
    v_chart = a_chart;
#endif
#ifdef FL_TEXSPACE   // texture-space passes: rasterise at the deformation UV
    gl_Position = vec4(a_duv * 2.0 - 1.0, 0.0, 1.0);
#else
    gl_Position = u_mvp * vec4(pos, 1.0);
#endif
}
