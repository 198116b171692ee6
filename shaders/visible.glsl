// visible.glsl: the surface point under this pixel rebuilt from a visibility buffer
// (fl_pass_visible.c: visible.frag wrote its triangle · FL_SLOTS + slot + 1 in 4 bytes). The
// triangle's three displaced vertices and static attributes are fetched and interpolated with
// perspective-correct barycentrics at the pixel centre; FL_TEXSPACE: the triangle lies at its
// deformation UV (affine). The derivatives are taken as llvmpipe takes them for a triangle's
// fragments, the plane extended where it does not cover: texture lookups per 2×2 quad from its
// first pixel (fl_grad_uv0, fl_grad_duv: skin_surface.glsl under FL_GRADS); dFdx of the position
// along the pixel's quad row, dFdy along its quad column (fl_dpos).
uniform sampler2D u_id;
uniform usamplerBuffer u_tri;       // RGBA32UI, 1 per triangle of the index buffer: its three indices
uniform samplerBuffer u_displaced;  // RGBA32F, 3 per vertex: (the displaced position, u0), (its normal, v0),
                                    // (its window position at u_size under the view, 1/w, 0): fl_pass_visible.c pack_vertices
uniform samplerBuffer u_static;     // RGBA32F, 4 per vertex: (uv0, deformation uv), tangent, TEXCOORD_0 tangent, (chart)
uniform vec2 u_size;                // the visibility buffer's size (its viewport)
// the point: as the face's vertex shaders output them
vec3 v_pos, v_nrm;
vec2 v_uv, v_duv;
vec4 v_tan, v_tan0;
float v_chart;
int fl_slot, fl_tri;   // the material slot, the triangle (its index in u_tri)
vec3 fl_dpos[2];
float fl_cross2(vec2 a, vec2 b) { return a.x * b.y - a.y * b.x; }
// perspective-correct barycentrics at window point q of the triangle s (window) with 1/w iw
vec3 fl_bary(vec2 q, vec2 s[3], vec3 iw)
{
    vec3 l = vec3(fl_cross2(s[1] - q, s[2] - q), fl_cross2(s[2] - q, s[0] - q), fl_cross2(s[0] - q, s[1] - q)) * iw;
    return l / (l.x + l.y + l.z);
}
void fl_visible_point()
{
    uvec4 bytes = uvec4(texelFetch(u_id, ivec2(gl_FragCoord.xy), 0) * 255.0 + 0.5);
    uint id = (bytes.r | (bytes.g << 8) | (bytes.b << 16) | (bytes.a << 24)) - 1u;
    int tri = int(id / uint(FL_SLOTS));
    fl_tri = tri;
    fl_slot = int(id % uint(FL_SLOTS));
    ivec3 vi = ivec3(texelFetch(u_tri, tri).xyz);
    vec3 P[3], N[3];
    vec4 A[3];   // (TEXCOORD_0 from the displaced texels, deformation uv from the static one: read only where used)
    vec2 s[3];
    vec3 iw;
    for (int k = 0; k < 3; k++) {
        vec4 pu = texelFetch(u_displaced, 3 * vi[k]), nv = texelFetch(u_displaced, 3 * vi[k] + 1);
        P[k] = pu.xyz, N[k] = nv.xyz;
        A[k] = vec4(pu.w, nv.w, texelFetch(u_static, 4 * vi[k]).zw);
#ifdef FL_TEXSPACE
        iw[k] = 1.0;
        s[k] = A[k].zw * u_size;
#else
        vec4 w = texelFetch(u_displaced, 3 * vi[k] + 2);   // ((mvp · (P, 1)).xy · (1/w) · ½ + ½) · u_size, 1/w
        iw[k] = w.z;
        s[k] = w.xy;
#endif
    }
    vec2 q = gl_FragCoord.xy, q0 = floor(q * 0.5) * 2.0 + 0.5;
    vec3 b = fl_bary(q, s, iw), b0 = fl_bary(q0, s, iw), bx = fl_bary(q0 + vec2(1.0, 0.0), s, iw),
         by = fl_bary(q0 + vec2(0.0, 1.0), s, iw);
    vec4 a = vec4(0.0), a0 = vec4(0.0), ax = vec4(0.0), ay = vec4(0.0);
    v_pos = vec3(0.0), v_nrm = vec3(0.0), v_tan = vec4(0.0), v_tan0 = vec4(0.0);
    for (int k = 0; k < 3; k++) {
        a += b[k] * A[k], a0 += b0[k] * A[k], ax += bx[k] * A[k], ay += by[k] * A[k];
        v_pos += b[k] * P[k], v_nrm += b[k] * N[k];
        v_tan += b[k] * texelFetch(u_static, 4 * vi[k] + 1);
        v_tan0 += b[k] * texelFetch(u_static, 4 * vi[k] + 2);
    }
    v_uv = a.xy, v_duv = a.zw;
    v_chart = texelFetch(u_static, 4 * vi[2] + 3).r;   // flat: the provoking (last) vertex's
    fl_grad_uv0[0] = fl_tex_st(ax.xy) - fl_tex_st(a0.xy), fl_grad_uv0[1] = fl_tex_st(ay.xy) - fl_tex_st(a0.xy);
    fl_grad_duv[0] = fl_tex_st(ax.zw) - fl_tex_st(a0.zw), fl_grad_duv[1] = fl_tex_st(ay.zw) - fl_tex_st(a0.zw);
#ifdef FL_TEXSPACE
    vec2 row = vec2(q0.x, q.y), col = vec2(q.x, q0.y);   // dFdx along this quad row, dFdy along this column
    vec3 r0 = fl_bary(row, s, iw), r1 = fl_bary(row + vec2(1.0, 0.0), s, iw);
    vec3 c0 = fl_bary(col, s, iw), c1 = fl_bary(col + vec2(0.0, 1.0), s, iw);
    vec3 p0 = vec3(0.0), p1 = vec3(0.0), p2 = vec3(0.0), p3 = vec3(0.0);
    for (int k = 0; k < 3; k++) p0 += r0[k] * P[k], p1 += r1[k] * P[k], p2 += c0[k] * P[k], p3 += c1[k] * P[k];
    fl_dpos[0] = p1 - p0, fl_dpos[1] = p3 - p2;
#endif
}
