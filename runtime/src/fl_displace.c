/* fl_displace.c: stage 4, displacement (docs/DESIGN.md §4.4): each deforming vertex moves by
 * TBN·D, D read bilinearly from the final map at its deformation UV; its normal turns with
 * the displaced tangent plane. CPU reference (the CPU path's vertex buffer) and the GL
 * pass (displace.vert: drawing, and transform feedback to read the vertices back). */
#include "fl_gl.h"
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

fl_status fl_displace_neighbours(const fl_mesh_view *m, float *edges, float *uvs, float *frames)
{
    if (!m || !edges || !uvs || !frames || !m->deform_uv) return fl_fail(FL_E_ARGUMENT, "fl_displace_neighbours: NULL argument");
    size_t nv = m->vertex_count;
    float *best = calloc(nv, sizeof *best);
    if (!best) return fl_fail(FL_E_NOMEM, "fl_displace_neighbours: out of memory");
    memset(edges, 0, nv * 6 * sizeof(float));
    memset(uvs, 0, nv * 4 * sizeof(float));
    memset(frames, 0, nv * 14 * sizeof(float));
    for (uint32_t t = 0; t + 2 < m->index_count; t += 3) {
        const uint32_t *f = m->indices + t;
        if (!(m->deform[f[0]] > 0.5f && m->deform[f[1]] > 0.5f && m->deform[f[2]] > 0.5f)) continue;
        const float *p0 = m->positions + 3 * f[0], *p1 = m->positions + 3 * f[1], *p2 = m->positions + 3 * f[2];
        float e1[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]}, e2[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]};
        float c[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
        float area = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
        for (int k = 0; k < 3; k++) {
            uint32_t v = f[k], a = f[(k + 1) % 3], b = f[(k + 2) % 3];   /* keeps the winding: e_a × e_b ∥ face normal */
            if (!(area > best[v])) continue;
            best[v] = area;
            for (int i = 0; i < 3; i++) {
                edges[6 * v + i] = m->positions[3 * a + i] - m->positions[3 * v + i];
                edges[6 * v + 3 + i] = m->positions[3 * b + i] - m->positions[3 * v + i];
            }
            memcpy(uvs + 4 * v, m->deform_uv + 2 * a, 2 * sizeof(float));
            memcpy(uvs + 4 * v + 2, m->deform_uv + 2 * b, 2 * sizeof(float));
            memcpy(frames + 14 * v, m->tangents + 4 * a, 4 * sizeof(float));
            memcpy(frames + 14 * v + 4, m->normals + 3 * a, 3 * sizeof(float));
            memcpy(frames + 14 * v + 7, m->tangents + 4 * b, 4 * sizeof(float));
            memcpy(frames + 14 * v + 11, m->normals + 3 * b, 3 * sizeof(float));
        }
    }
    free(best);
    return FL_OK;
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

/* TBN·d for a frame given as T (xyzw, w = handedness) and N. */
static void frame_apply(const float *T4, const float *N, const float *d, float *out)
{
    float B[3];
    cross3(N, T4, B);
    for (int c = 0; c < 3; c++) out[c] = T4[c] * d[0] + T4[3] * B[c] * d[1] + N[c] * d[2];
}

static void displace_range(const fl_mesh_view *m, const float *edges, const float *uvs, const float *frames, int w,
                           int h, const float *map, float *out_pos, float *out_nrm, uint32_t v0, uint32_t v1)
{
    for (uint32_t v = v0; v < v1; v++) {
        const float *P = m->positions + 3 * v, *N = m->normals + 3 * v, *T4 = m->tangents + 4 * v;
        float T[3] = {T4[0], T4[1], T4[2]}, B[3];
        cross3(N, T, B);
        for (int c = 0; c < 3; c++) B[c] *= T4[3];
        float *po = out_pos + 3 * v, *no = out_nrm + 3 * v;
        memcpy(po, P, 3 * sizeof(float));
        memcpy(no, N, 3 * sizeof(float));
        if (!(m->deform[v] > 0.5f)) continue;
        float d[3];
        sample_map(map, w, h, m->deform_uv + 2 * v, d);
        for (int c = 0; c < 3; c++) po[c] = P[c] + (T[c] * d[0] + B[c] * d[1] + N[c] * d[2]);
        const float *ea0 = edges + 6 * v, *eb0 = edges + 6 * v + 3;
        float n0[3];
        cross3(ea0, eb0, n0);
        if (!(dot3(n0, n0) > 0.0f)) continue;
        float da[3], db[3], ma[3], mb[3], ea[3], eb[3], n1[3];
        const float *fr = frames + 14 * v;
        sample_map(map, w, h, uvs + 4 * v, da);
        sample_map(map, w, h, uvs + 4 * v + 2, db);
        frame_apply(fr, fr + 4, da, ma);       /* each neighbour moves in its own frame */
        frame_apply(fr + 7, fr + 11, db, mb);
        for (int c = 0; c < 3; c++) {
            float mv = T[c] * d[0] + B[c] * d[1] + N[c] * d[2];
            ea[c] = ea0[c] + (ma[c] - mv);
            eb[c] = eb0[c] + (mb[c] - mv);
        }
        cross3(ea, eb, n1);
        if (!(dot3(n1, n1) > 0.0f)) continue;
        normalize3(n0);
        normalize3(n1);
        /* Rotate N by the rotation taking n0 to n1 (Rodrigues, as in displace.vert). */
        float r[3], vx[3], vn[3];
        cross3(n0, n1, vx);
        float c = dot3(n0, n1);
        if (c < -0.999f) {
            memcpy(r, n1, sizeof r);
        } else {
            cross3(vx, N, vn);
            float k = dot3(vx, N) / (1.0f + c);
            for (int i = 0; i < 3; i++) r[i] = N[i] * c + vn[i] + vx[i] * k;
        }
        normalize3(r);
        memcpy(no, r, sizeof r);
    }
}

void fl_displace_cpu(const fl_mesh_view *m, const float *edges, const float *uvs, const float *frames, int w, int h,
                     const float *map, float *out_pos, float *out_nrm)
{
    displace_range(m, edges, uvs, frames, w, h, map, out_pos, out_nrm, 0, m->vertex_count);
}

typedef struct displace_job {
    const fl_mesh_view *m;
    const float *edges, *uvs, *frames, *map;
    int w, h;
    float *pos, *nrm;
} displace_job;

enum { DISPLACE_CHUNK = 1024 };   /* vertices per task */

static void displace_chunks(void *ctx, int c0, int c1)
{
    const displace_job *j = ctx;
    uint32_t v0 = (uint32_t)c0 * DISPLACE_CHUNK, v1 = (uint32_t)c1 * DISPLACE_CHUNK;
    if (v1 > j->m->vertex_count) v1 = j->m->vertex_count;
    displace_range(j->m, j->edges, j->uvs, j->frames, j->w, j->h, j->map, j->pos, j->nrm, v0, v1);
}

void fl_displace_cpu_threads(const fl_mesh_view *m, const float *edges, const float *uvs, const float *frames, int w,
                             int h, const float *map, float *out_pos, float *out_nrm, fl_threads *t)
{
    displace_job j = {m, edges, uvs, frames, map, w, h, out_pos, out_nrm};
    int chunks = (int)((m->vertex_count + DISPLACE_CHUNK - 1) / DISPLACE_CHUNK);
    fl_threads_run(t, chunks, 2, displace_chunks, &j);
}

/* ---- GL pass ---------------------------------------------------------------------------- */
static GLuint feedback_prog;
static unsigned feedback_epoch;

static void set_map(GLuint pr, GLuint map_tex, int w, int h)
{
    flgl.ActiveTexture(GL_TEXTURE1);
    flgl.BindTexture(GL_TEXTURE_2D, map_tex);
    flgl.Uniform1i(flgl.GetUniformLocation(pr, "u_map"), 1);
    flgl.Uniform2i(flgl.GetUniformLocation(pr, "u_size"), w, h);
}

fl_status fl_displace_gl_feedback(GLuint vao, uint32_t vertex_count, GLuint map_tex, int w, int h,
                                  float *pos, float *nrm)
{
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
    set_map(feedback_prog, map_tex, w, h);
    static const float identity[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    flgl.UniformMatrix4fv(flgl.GetUniformLocation(feedback_prog, "u_mvp"), 1, GL_FALSE, identity);
    flgl.Enable(GL_RASTERIZER_DISCARD);
    flgl.BindVertexArray(vao);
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
    flgl.ActiveTexture(GL_TEXTURE1);
    flgl.BindTexture(GL_TEXTURE_2D, 0);
    flgl.ActiveTexture(GL_TEXTURE0);
    flgl.UseProgram(0);
    return st;
}
