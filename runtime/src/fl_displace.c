/* fl_displace.c: stage 4, displacement (docs/DESIGN.md §4.4): each deforming vertex moves by
 * TBN·D, D read bilinearly from the final map at its deformation UV; its normal turns with
 * the displaced surface (the ring of triangles, facelib.h). CPU reference (the CPU path's
 * vertex buffer) and the GL pass (displace.vert: drawing, and transform feedback to read the
 * vertices back). */
#include "fl_gl.h"
#include "fl_displace_simd.h"
#include "fl_threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Texel coordinates of a deformation UV (v up): texel centres at integers, y = row. */
static void uv_to_texel(const float *uv, int w, int h, float *px, float *py)
{
    *px = uv[0] * (float)w - 0.5f;
    *py = (1.0f - uv[1]) * (float)h - 0.5f;
}

/* Vertices at one position whose normals agree (UV-seam copies) form one group: sort by
 * position, then split each run by normal. */
static const float *g_sort_pos;
static int by_position(const void *a, const void *b)
{
    const float *p = g_sort_pos + 3 * *(const uint32_t *)a, *q = g_sort_pos + 3 * *(const uint32_t *)b;
    for (int c = 0; c < 3; c++)
        if (p[c] != q[c]) return p[c] < q[c] ? -1 : 1;
    return *(const uint32_t *)a < *(const uint32_t *)b ? -1 : 1;
}

#define FL_RING_WELD_DOT 0.9f   /* copies whose normals are within ~25° share a ring */

static void ring_normal(const fl_displace_rings *r, uint32_t v, const float *pos, float *n);
static float dot3(const float *a, const float *b);
static void normalize3(float *a);

fl_status fl_displace_rings_build(const fl_mesh_view *m, fl_displace_rings *out)
{
    if (!m || !out) return fl_fail(FL_E_ARGUMENT, "fl_displace_rings_build: NULL argument");
    memset(out, 0, sizeof *out);
    size_t nv = m->vertex_count, nt = m->index_count / 3;
    uint32_t *order = malloc(nv * sizeof *order), *group = malloc(nv * sizeof *group);
    uint32_t *gcount = NULL, *gfirst = NULL, *gfill = NULL;
    fl_status st = FL_OK;
    if (!order || !group) goto nomem;
    for (uint32_t v = 0; v < nv; v++) order[v] = v;
    g_sort_pos = m->positions;
    qsort(order, nv, sizeof *order, by_position);
    uint32_t groups = 0;
    for (size_t i = 0; i < nv;) {
        size_t j = i + 1;
        while (j < nv && !memcmp(m->positions + 3 * order[i], m->positions + 3 * order[j], 3 * sizeof(float))) j++;
        for (size_t k = i; k < j; k++) {       /* a run of copies: join the first earlier copy that agrees */
            const float *n = m->normals + 3 * order[k];
            group[order[k]] = UINT32_MAX;
            for (size_t q = i; q < k; q++) {
                const float *o = m->normals + 3 * order[q];
                if (n[0] * o[0] + n[1] * o[1] + n[2] * o[2] > FL_RING_WELD_DOT) { group[order[k]] = group[order[q]]; break; }
            }
            if (group[order[k]] == UINT32_MAX) group[order[k]] = groups++;
        }
        i = j;
    }
    gcount = calloc(groups + 1, sizeof *gcount), gfirst = calloc(groups + 1, sizeof *gfirst);
    gfill = calloc(groups + 1, sizeof *gfill);
    out->first = malloc(nv * sizeof *out->first), out->count = malloc(nv * sizeof *out->count);
    if (!gcount || !gfirst || !gfill || !out->first || !out->count) goto nomem;
    for (size_t t = 0; t < nt; t++)
        for (int k = 0; k < 3; k++) gcount[group[m->indices[3 * t + k]]]++;
    size_t total = 0;
    for (uint32_t g = 0; g < groups; g++) gfirst[g] = (uint32_t)total, total += gcount[g];
    out->tri = malloc((total ? total : 1) * 3 * sizeof *out->tri);
    if (!out->tri) goto nomem;
    for (size_t t = 0; t < nt; t++)
        for (int k = 0; k < 3; k++) {
            const uint32_t *f = m->indices + 3 * t;
            uint32_t g = group[f[k]], e = gfirst[g] + gfill[g]++;
            out->tri[3 * e] = f[k], out->tri[3 * e + 1] = f[(k + 1) % 3], out->tri[3 * e + 2] = f[(k + 2) % 3];
        }
    for (uint32_t v = 0; v < nv; v++) out->first[v] = gfirst[group[v]], out->count[v] = gcount[group[v]];
    out->vertex_count = (uint32_t)nv, out->entry_count = (uint32_t)total;
    out->group = group, out->group_count = groups, group = NULL;
    /* the rest normal of each ring, as normals_range computes it (the same bits), once */
    if (!(out->rest_normal = malloc((nv ? nv : 1) * 3 * sizeof(float)))) goto nomem;
    for (uint32_t v = 0; v < nv; v++) {
        float *n = out->rest_normal + 3 * (size_t)v;
        ring_normal(out, v, m->positions, n);
        if (dot3(n, n) > 0.0f) normalize3(n);
        else n[0] = n[1] = n[2] = 0.0f;
    }
    goto done;
nomem:
    fl_displace_rings_free(out);
    st = fl_fail(FL_E_NOMEM, "fl_displace_rings_build: out of memory (%zu vertices)", nv);
done:
    free(order), free(group), free(gcount), free(gfirst), free(gfill);
    return st;
}

void fl_displace_rings_free(fl_displace_rings *r)
{
    if (!r) return;
    free(r->first), free(r->count), free(r->tri), free(r->rest_normal), free(r->group);
    memset(r, 0, sizeof *r);
}

/* The shader's arithmetic, in the same order (GLSL mix(a, b, t) = a·(1 − t) + b·t). */
static void texel(const float *map, int w, int h, int x, int y, float out[3])
{
    x = x < 0 ? 0 : x >= w ? w - 1 : x;
    y = y < 0 ? 0 : y >= h ? h - 1 : y;
    const float *s = map + ((size_t)y * (size_t)w + (size_t)x) * 4;
    out[0] = s[0], out[1] = s[1], out[2] = s[2];
}

static void bilinear(const float *map, int w, int h, float px, float py, float out[3])
{
    float fx = floorf(px), fy = floorf(py), tx = px - fx, ty = py - fy;
    int ix = (int)fx, iy = (int)fy;
    float t00[3], t10[3], t01[3], t11[3];
    texel(map, w, h, ix, iy, t00);
    texel(map, w, h, ix + 1, iy, t10);
    texel(map, w, h, ix, iy + 1, t01);
    texel(map, w, h, ix + 1, iy + 1, t11);
    for (int c = 0; c < 3; c++) {
        float a = t00[c] * (1.0f - tx) + t10[c] * tx;
        float b = t01[c] * (1.0f - tx) + t11[c] * tx;
        out[c] = a * (1.0f - ty) + b * ty;
    }
}

static void cross3(const float *a, const float *b, float *o)
{
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}
static float dot3(const float *a, const float *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static void normalize3(float *a)
{
    float l = sqrtf(dot3(a, a));
    if (l > 0) a[0] /= l, a[1] /= l, a[2] /= l;
}

static void sample_map(const float *map, int w, int h, const float *uv, float out[3])
{
    float px, py;
    uv_to_texel(uv, w, h, &px, &py);
    bilinear(map, w, h, px, py, out);
}

/* p + TBN·D(uv) for a deforming vertex, p for a static one (displace.vert: displaced_vertex()),
 * TBN the displacement frame. */
static void displaced(const fl_mesh_view *m, int w, int h, const float *map, uint32_t v, float *po)
{
    const float *P = m->positions + 3 * v, *N = fl_disp_normal(m, v), *T = fl_disp_tangent(m, v);
    memcpy(po, P, 3 * sizeof(float));
    if (!(m->deform[v] > 0.5f)) return;
    float B[3], d[3];
    cross3(N, T, B);
    sample_map(map, w, h, m->deform_uv + 2 * v, d);
    for (int c = 0; c < 3; c++) po[c] = P[c] + (T[c] * d[0] + T[3] * B[c] * d[1] + N[c] * d[2]);
}

/* Σ over the ring of (p_a − p_c) × (p_b − p_c): twice the area-weighted normal. */
static void ring_normal(const fl_displace_rings *r, uint32_t v, const float *pos, float *n)
{
    n[0] = n[1] = n[2] = 0.0f;
    for (uint32_t e = r->first[v]; e < r->first[v] + r->count[v]; e++) {
        const float *pc = pos + 3 * r->tri[3 * e], *pa = pos + 3 * r->tri[3 * e + 1], *pb = pos + 3 * r->tri[3 * e + 2];
        float ea[3] = {pa[0] - pc[0], pa[1] - pc[1], pa[2] - pc[2]}, eb[3] = {pb[0] - pc[0], pb[1] - pc[1], pb[2] - pc[2]}, x[3];
        cross3(ea, eb, x);
        n[0] += x[0], n[1] += x[1], n[2] += x[2];
    }
}

/* Normals of vertices [v0, v1) from the displaced positions of all vertices. sums: the
 * displaced ring sums per ring (ring_sums) and the rest normals built with the rings, else
 * both summed here (the reference); the same bits either way. */
static void normals_range(const fl_mesh_view *m, const fl_displace_rings *r, const float *pos, const float *sums,
                          float *out_nrm, uint32_t v0, uint32_t v1)
{
    for (uint32_t v = v0; v < v1; v++) {
        const float *N = m->normals + 3 * v;
        float *no = out_nrm + 3 * v, n0[3], n1[3];
        memcpy(no, N, 3 * sizeof(float));
        if (!(m->deform[v] > 0.5f)) continue;
        if (sums) {
            memcpy(n0, r->rest_normal + 3 * (size_t)v, sizeof n0);   /* unit, or 0 */
            memcpy(n1, sums + 4 * (size_t)r->group[v], sizeof n1);
        } else {
            ring_normal(r, v, m->positions, n0);
            ring_normal(r, v, pos, n1);
        }
        if (!(dot3(n0, n0) > 0.0f) || !(dot3(n1, n1) > 0.0f)) continue;
        if (!sums) normalize3(n0);
        normalize3(n1);
        /* Rotate N by the rotation taking n0 to n1 (Rodrigues, as in displace.vert). */
        float rr[3], vx[3], vn[3];
        cross3(n0, n1, vx);
        float c = dot3(n0, n1);
        if (c < -0.999f) {
            memcpy(rr, n1, sizeof rr);
        } else {
            cross3(vx, N, vn);
            float k = dot3(vx, N) / (1.0f + c);
            for (int i = 0; i < 3; i++) rr[i] = N[i] * c + vn[i] + vx[i] * k;
        }
        normalize3(rr);
        memcpy(no, rr, sizeof rr);
    }
}

void fl_displace_cpu(const fl_mesh_view *m, const fl_displace_rings *r, int w, int h, const float *map,
                     float *out_pos, float *out_nrm)
{
    for (uint32_t v = 0; v < m->vertex_count; v++) displaced(m, w, h, map, v, out_pos + 3 * v);
    normals_range(m, r, out_pos, NULL, out_nrm, 0, m->vertex_count);
}

/* Threaded: positions over vertex chunks; with AVX2, the displaced ring sums in triangle order
 * (each triangle's three corner products once, not once per ring it is in: a ring's entries
 * are its triangles in index order, so every ring sums the same terms in the same order as
 * ring_normal), split by ring ranges; then (every position known) normals over chunks. */
typedef struct displace_job {
    const fl_mesh_view *m;
    const fl_displace_rings *r;
    const float *map;
    int w, h;
    float *pos, *nrm;
    int simd, parts;   /* fl_displace_avx2_* first; ring ranges of the ring sums */
    float *ring_sum;   /* the caller's scratch: 4 per ring */
} displace_job;

enum { DISPLACE_CHUNK = 1024 };   /* vertices per task */

static void chunk_range(const displace_job *j, int c0, int c1, uint32_t *v0, uint32_t *v1)
{
    *v0 = (uint32_t)c0 * DISPLACE_CHUNK, *v1 = (uint32_t)c1 * DISPLACE_CHUNK;
    if (*v1 > j->m->vertex_count) *v1 = j->m->vertex_count;
}

/* AVX2 where the CPU has it (fl_displace_avx2.c: the same bits), plain C for the rest */
static void position_chunks(void *ctx, int c0, int c1)
{
    const displace_job *j = ctx;
    uint32_t v0, v1;
    chunk_range(j, c0, c1, &v0, &v1);
    if (j->simd) v0 = fl_displace_avx2_positions(j->m, j->w, j->h, j->map, v0, v1, j->pos);
    for (uint32_t v = v0; v < v1; v++) displaced(j->m, j->w, j->h, j->map, v, j->pos + 3 * v);
}

/* rings [g0, g1) of part p: each part reads every triangle and sums the corners of its rings */
static void sum_parts(void *ctx, int p0, int p1)
{
    const displace_job *j = ctx;
    uint32_t G = j->r->group_count;
    for (int p = p0; p < p1; p++)
        fl_displace_avx2_ring_sums(j->m, j->r, j->pos, (uint32_t)((uint64_t)G * (uint64_t)p / (uint64_t)j->parts),
                                   (uint32_t)((uint64_t)G * (uint64_t)(p + 1) / (uint64_t)j->parts), j->ring_sum);
}

static void normal_chunks(void *ctx, int c0, int c1)
{
    const displace_job *j = ctx;
    uint32_t v0, v1;
    chunk_range(j, c0, c1, &v0, &v1);
    const float *sums = j->simd ? j->ring_sum : NULL;
    if (sums) v0 = fl_displace_avx2_normals(j->m, j->r, sums, v0, v1, j->nrm);
    normals_range(j->m, j->r, j->pos, sums, j->nrm, v0, v1);
}

void fl_displace_cpu_threads(const fl_mesh_view *m, const fl_displace_rings *r, int w, int h, const float *map,
                             float *out_pos, float *out_nrm, float *ring_sum, fl_threads *t)
{
    displace_job j = {m, r, map, w, h, out_pos, out_nrm, fl_displace_avx2_usable() && ring_sum && r->rest_normal,
                      fl_threads_count(t), ring_sum};
    int chunks = (int)((m->vertex_count + DISPLACE_CHUNK - 1) / DISPLACE_CHUNK);
    fl_threads_run(t, chunks, 2, position_chunks, &j);
    if (j.simd) fl_threads_run(t, j.parts, 1, sum_parts, &j);
    fl_threads_run(t, chunks, 2, normal_chunks, &j);
}

/* ---- GL pass ---------------------------------------------------------------------------- */
#define TABLE_W 1024   /* rows of 1024 texels: GL 3.3 promises 1024² textures */

static fl_status table_texture(const float *rgba, size_t texels, GLuint *out, size_t *bytes)
{
    size_t rows = (texels + TABLE_W - 1) / TABLE_W;
    GLint most = 0;
    flgl.GetIntegerv(GL_MAX_TEXTURE_SIZE, &most);
    if (rows == 0) rows = 1;
    if ((GLint)rows > most) return fl_fail(FL_E_UNSUPPORTED, "displacement tables: %zu rows of %d texels, the GL allows %d", rows, TABLE_W, most);
    float *pad = calloc(rows * TABLE_W * 4, sizeof(float));
    if (!pad) return fl_fail(FL_E_NOMEM, "displacement tables: out of memory");
    memcpy(pad, rgba, texels * 4 * sizeof(float));
    fl_status st = fl_gl_texture_2d(GL_RGBA32F, TABLE_W, (int)rows, GL_RGBA, GL_FLOAT, pad, 0, out);
    free(pad);
    *bytes += rows * TABLE_W * 16;
    return st;
}

fl_status fl_displace_gl_tables(const fl_mesh_view *m, const fl_displace_rings *r, GLuint *verts_tex, GLuint *ring_tex,
                                size_t *gpu_bytes)
{
    size_t nv = m->vertex_count, ne = r->entry_count;
    float *vt = calloc(nv * 16 + 4, sizeof(float)), *rt = calloc(ne * 4 + 4, sizeof(float));
    if (!vt || !rt) { free(vt), free(rt); return fl_fail(FL_E_NOMEM, "displacement tables: out of memory"); }
    for (size_t v = 0; v < nv; v++) {
        float *o = vt + 16 * v;
        memcpy(o, m->positions + 3 * v, 12), o[3] = m->deform[v];
        memcpy(o + 4, m->deform_uv + 2 * v, 8);
        memcpy(o + 8, fl_disp_tangent(m, v), 16);   /* the displacement frame */
        memcpy(o + 12, fl_disp_normal(m, v), 12);
    }
    for (size_t e = 0; e < ne; e++)
        for (int k = 0; k < 3; k++) rt[4 * e + k] = (float)r->tri[3 * e + k];
    fl_status st = table_texture(vt, nv * 4, verts_tex, gpu_bytes);
    if (!st) st = table_texture(rt, ne ? ne : 1, ring_tex, gpu_bytes);
    free(vt), free(rt);
    return st;
}

static GLuint feedback_prog;
static unsigned feedback_epoch;

static void set_map(GLuint pr, const fl_displace_gl *g)
{
    flgl.ActiveTexture(GL_TEXTURE1);
    flgl.BindTexture(GL_TEXTURE_2D, g->map_tex);
    flgl.Uniform1i(flgl.GetUniformLocation(pr, "u_map"), 1);
    flgl.Uniform2i(flgl.GetUniformLocation(pr, "u_size"), g->w, g->h);
    flgl.ActiveTexture(GL_TEXTURE2);
    flgl.BindTexture(GL_TEXTURE_2D, g->verts_tex);
    flgl.Uniform1i(flgl.GetUniformLocation(pr, "u_verts"), 2);
    flgl.ActiveTexture(GL_TEXTURE3);
    flgl.BindTexture(GL_TEXTURE_2D, g->ring_tex);
    flgl.Uniform1i(flgl.GetUniformLocation(pr, "u_ring"), 3);
}

void fl_displace_gl_eye_turn(GLuint prog, const float *eye_turn)
{
    flgl.Uniform1i(flgl.GetUniformLocation(prog, "u_eye_on"), eye_turn != NULL);
    if (eye_turn) flgl.UniformMatrix4fv(flgl.GetUniformLocation(prog, "u_eye_turn"), 2, GL_FALSE, eye_turn);
}

static void unbind_units(int n)
{
    for (int u = n - 1; u >= 0; u--) {
        flgl.ActiveTexture((GLenum)(GL_TEXTURE0 + u));
        flgl.BindTexture(GL_TEXTURE_2D, 0);
    }
}

fl_status fl_displace_gl_feedback(const fl_displace_gl *g, float *pos, float *nrm)
{
    uint32_t vertex_count = g->vertex_count;
    if (!feedback_prog || feedback_epoch != fl_gl_epoch) {
        static const char *const varyings[2] = {"v_pos", "v_nrm"};
        feedback_prog = 0;
        fl_status st = fl_gl_program("displace (feedback)", fl_shader_source("displace.vert"), NULL, varyings, 2,
                                     &feedback_prog);
        if (st) return st;
        feedback_epoch = fl_gl_epoch;
    }
    /* Surfaceless EGL has no default framebuffer, and a draw needs a complete one even with
     * the rasteriser off: a 1×1 target stands in. */
    GLuint dummy_tex = 0, dummy_fbo = 0;
    fl_status st = fl_gl_texture_2d(GL_RGBA8, 1, 1, GL_RGBA, GL_UNSIGNED_BYTE, NULL, 0, &dummy_tex);
    if (!st) st = fl_gl_fbo(dummy_tex, &dummy_fbo);
    if (st) {
        if (dummy_tex) flgl.DeleteTextures(1, &dummy_tex);
        return st;
    }
    flgl.BindFramebuffer(GL_FRAMEBUFFER, dummy_fbo);
    size_t bytes = (size_t)vertex_count * 6 * sizeof(float);
    GLuint buf = 0;
    flgl.GenBuffers(1, &buf);
    flgl.BindBuffer(GL_TRANSFORM_FEEDBACK_BUFFER, buf);
    flgl.BufferData(GL_TRANSFORM_FEEDBACK_BUFFER, (GLsizeiptr)bytes, NULL, GL_STREAM_READ);
    flgl.BindBufferBase(GL_TRANSFORM_FEEDBACK_BUFFER, 0, buf);
    flgl.UseProgram(feedback_prog);
    set_map(feedback_prog, g);
    fl_displace_gl_eye_turn(feedback_prog, g->eye_turn);
    static const float identity[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    flgl.UniformMatrix4fv(flgl.GetUniformLocation(feedback_prog, "u_mvp"), 1, GL_FALSE, identity);
    flgl.Enable(GL_RASTERIZER_DISCARD);
    flgl.BindVertexArray(g->vao);
    flgl.BeginTransformFeedback(GL_POINTS);
    flgl.DrawArrays(GL_POINTS, 0, (GLsizei)vertex_count);
    flgl.EndTransformFeedback();
    flgl.BindVertexArray(0);
    flgl.Disable(GL_RASTERIZER_DISCARD);
    st = fl_gl_check("displace transform feedback");
    float *tmp = st ? NULL : malloc(bytes);
    if (!st && !tmp) st = fl_fail(FL_E_NOMEM, "fl_displace_gl_feedback: out of memory");
    if (!st) {
        flgl.GetBufferSubData(GL_TRANSFORM_FEEDBACK_BUFFER, 0, (GLsizeiptr)bytes, tmp);
        for (uint32_t v = 0; v < vertex_count; v++) {
            memcpy(pos + 3 * v, tmp + 6 * v, 3 * sizeof(float));
            memcpy(nrm + 3 * v, tmp + 6 * v + 3, 3 * sizeof(float));
        }
        st = fl_gl_check("read transform feedback");
    }
    free(tmp);
    flgl.BindBufferBase(GL_TRANSFORM_FEEDBACK_BUFFER, 0, 0);
    flgl.BindBuffer(GL_TRANSFORM_FEEDBACK_BUFFER, 0);
    flgl.DeleteBuffers(1, &buf);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    flgl.DeleteFramebuffers(1, &dummy_fbo);
    flgl.DeleteTextures(1, &dummy_tex);
    unbind_units(4);
    flgl.UseProgram(0);
    return st;
}
