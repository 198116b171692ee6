#version 330 core
// final_visible.frag: the composition shaded once per covered pixel (fl_pass_visible.c) from
// the visibility buffer: the pixel's triangle, its three displaced vertices and their static
// attributes are fetched, the point's perspective-correct barycentrics computed at the pixel
// centre (and at its 2×2 quad's pixels: the texture lookups' derivatives), and fl_shade
// (skin_shade.glsl) shades it with the slot's material.
#include "lights.glsl"
#include "shadow.glsl"
#include "skin_surface.glsl"
#include "skin.glsl"
#include "skin_shade.glsl"
uniform sampler2D u_id;             // visible.frag: triangle · FL_SLOTS + slot + 1, in 4 bytes
uniform usamplerBuffer u_index;     // the face's index buffer
uniform samplerBuffer u_displaced;  // R32F: the displaced positions (3 per vertex), then the normals
uniform samplerBuffer u_static;     // RGBA32F, 4 per vertex: (uv0, deformation uv), tangent, TEXCOORD_0 tangent, (chart)
uniform int u_vertices;
uniform mat4 u_mvp;
uniform vec2 u_size;                // the visibility buffer's size (its viewport)
uniform vec4 u_mat[3 * FL_SLOTS];   // per slot: (tint, ±f0: − = no scatter), (roughness ×2, lobe mix, ρs), albedo override
out vec4 o_color;
vec3 displaced(int i) { return vec3(texelFetch(u_displaced, i).r, texelFetch(u_displaced, i + 1).r, texelFetch(u_displaced, i + 2).r); }
float cross2(vec2 a, vec2 b) { return a.x * b.y - a.y * b.x; }
// perspective-correct barycentrics at window point q of the triangle s (window) with 1/w iw
vec3 bary(vec2 q, vec2 s0, vec2 s1, vec2 s2, vec3 iw)
{
    vec3 l = vec3(cross2(s1 - q, s2 - q), cross2(s2 - q, s0 - q), cross2(s0 - q, s1 - q)) * iw;
    return l / (l.x + l.y + l.z);
}
void main()
{
    uvec4 bytes = uvec4(texelFetch(u_id, ivec2(gl_FragCoord.xy), 0) * 255.0 + 0.5);
    uint id = (bytes.r | (bytes.g << 8) | (bytes.b << 16) | (bytes.a << 24)) - 1u;
    int tri = int(id / uint(FL_SLOTS)), slot = int(id % uint(FL_SLOTS));
    ivec3 vi = ivec3(texelFetch(u_index, 3 * tri).r, texelFetch(u_index, 3 * tri + 1).r, texelFetch(u_index, 3 * tri + 2).r);
    vec3 P[3], N[3];
    vec2 s[3];
    vec3 iw;
    for (int k = 0; k < 3; k++) {
        P[k] = displaced(3 * vi[k]);
        N[k] = displaced(3 * (u_vertices + vi[k]));
        vec4 c = u_mvp * vec4(P[k], 1.0);
        iw[k] = 1.0 / c.w;
        s[k] = (c.xy * iw[k] * 0.5 + 0.5) * u_size;
    }
    // the derivatives as llvmpipe takes them for a triangle's fragments: per 2×2 quad, from its
    // first pixel to the next along x and along y (the plane extended where it does not cover)
    vec2 q = gl_FragCoord.xy, q0 = floor(q * 0.5) * 2.0 + 0.5;
    vec3 b = bary(q, s[0], s[1], s[2], iw), b0 = bary(q0, s[0], s[1], s[2], iw),
         bx = bary(q0 + vec2(1.0, 0.0), s[0], s[1], s[2], iw), by = bary(q0 + vec2(0.0, 1.0), s[0], s[1], s[2], iw);
    vec4 uvs = vec4(0.0), uv0 = vec4(0.0), uvx = vec4(0.0), uvy = vec4(0.0), t = vec4(0.0), t0 = vec4(0.0);
    vec3 pos = vec3(0.0), nrm = vec3(0.0);
    for (int k = 0; k < 3; k++) {
        vec4 a = texelFetch(u_static, 4 * vi[k]);
        uvs += b[k] * a, uv0 += b0[k] * a, uvx += bx[k] * a, uvy += by[k] * a;
        t += b[k] * texelFetch(u_static, 4 * vi[k] + 1);
        t0 += b[k] * texelFetch(u_static, 4 * vi[k] + 2);
        pos += b[k] * P[k], nrm += b[k] * N[k];
    }
    float chart = texelFetch(u_static, 4 * vi[2] + 3).r;   // flat: the provoking (last) vertex's
    fl_grad_uv0[0] = fl_tex_st(uvx.xy) - fl_tex_st(uv0.xy), fl_grad_uv0[1] = fl_tex_st(uvy.xy) - fl_tex_st(uv0.xy);
    fl_grad_duv[0] = fl_tex_st(uvx.zw) - fl_tex_st(uv0.zw), fl_grad_duv[1] = fl_tex_st(uvy.zw) - fl_tex_st(uv0.zw);
    vec4 m0 = u_mat[3 * slot], m1 = u_mat[3 * slot + 1];
    fl_material m = fl_material(m0.rgb, m1.xy, m1.z, m1.w, abs(m0.w), u_mat[3 * slot + 2], m0.w > 0.0);
    o_color = vec4(fl_shade(pos, nrm, uvs.xy, t0, uvs.zw, t, chart, m), 1.0);
}
