/* fl_pass_visible.c: the composition through a visibility buffer, for a face whose vertices
 * the CPU displaced (fl_pass_final.c sends it here). Three draws:
 *   1. the face into a visibility buffer: per pixel the nearest triangle and its material slot
 *      (visible.frag: one integer, nothing interpolated) and its depth;
 *   2. one pass over that buffer (final_visible.frag), depth-tested against it so only covered
 *      pixels run: each fetches its triangle's three displaced vertices and static attributes,
 *      rebuilds the point (perspective-correct barycentrics, the lookups' derivatives one pixel
 *      along x and y) and shades it with fl_shade, as final.frag does per fragment;
 *   3. colour and depth into the application's framebuffer where a surface is (visible_copy.frag).
 * Why: llvmpipe runs the fragment shader on every 4×4 block a triangle touches, whole, and sets
 * up every varying of every triangle; ICT's 52k triangles cover ~1.5 pixels each at 512², so
 * forward shading paid for ~10 lanes and 19 varyings per covered pixel. The interpolation is
 * ours: the pixels equal final.frag's or differ by float rounding (test_golden compares them). */
#include "fl_pass.h"

#ifdef __clang__   /* the float arithmetic as written (it must round as llvmpipe's): clang would fuse a·b + c where the target has FMA */
#pragma STDC FP_CONTRACT OFF
#endif

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define SLOTS FL_VISIBLE_SLOTS

/* Everything the shading of a CPU-drawn visibility buffer reads: equal to the last draw's, the
 * picture is that draw's (memcmp'd whole: zeroed first). Texture contents by their passes'
 * numbers: the displaced vertices and final map (the wrinkle factor is made from it), the shadow
 * map, the irradiance (and so its scatter); the rest is the face's own, made once. */
typedef struct shade_inputs {
    unsigned epoch, displaced_gen, shadow_gen, irradiance_gen, surface_flags;
    int w, h, lod, slot;
    GLuint tex[9];
    fl_render_options opt;
    fl_view view;
    float light_vp[16], wrinkle_gain, mat[12 * SLOTS];
} shade_inputs;

/* What the CPU writes for the GL each frame (the ids and depths it drew, the displaced vertices) is
 * double-buffered: the next frame writes the other copy while the GL may still read this one, so
 * the CPU's next frame never waits for the GL's (llvmpipe waits on a write to anything in flight). */
struct fl_visible {
    int w, h;
    GLuint id[2], depth[2], shaded, fbo_id[2], fbo_shade[2];   /* RGBA8 ids, 24-bit depth (+ 8 unused stencil bits), RGBA8 colour */
    int slot;                                      /* the id/depth copy the last draw used */
    int pending[2][4];                             /* per copy: the box changed since it was last written (x0 > x1: none) */
    GLuint static_buf[FL_MAX_LODS];                /* per LOD: 4 RGBA32F texels per vertex (final_visible.frag) */
    GLuint tri_buf[FL_MAX_LODS];                   /* per LOD: the IBO's triangles as one RGBA32UI texel each (i0, i1, i2, 0) */
    GLuint tbo_static, tbo_index, tbo_displaced[2];   /* buffer textures over those, the face's indices and vertices */
    GLuint packed_buf[2];                          /* the displaced vertices as 3 RGBA32F texels each (pack_vertices) */
    int packed_slot, packed_lod;                   /* the copy written last (= packed), its LOD + 1, view and size */
    float packed_mvp[16], packed_size[2];
    float *packed;
    uint32_t packed_n;
    /* where the shading and the copy run when the CPU drew the ids: per 16 rows of the covered box
     * the box of the ids there (x0, y0, x1, y1), each drawn scissored; none: the whole box */
    int (*rect)[4];
    int rect_cap, rect_n;
    fl_pass_variants id_prog, shade_prog;
    fl_gl_cached_program copy, copy_depth;   /* copy_depth: into a target with a depth buffer (no discard) */
    /* a face at rest: the second draw with the same inputs shades into `shaded` and copies it, the
     * next ones only copy it (`kept`: it holds the picture of `last`) */
    shade_inputs last;
    int last_valid, kept, ids_moved;   /* ids_moved: the CPU drew other ids than the last draw's */
    /* texture space (fl_visible_irradiance): the deformation UV's layout never changes, so its
     * visibility buffer is drawn once per LOD and size; its depth marks the covered texels */
    int uv_size, uv_lod;
    GLuint uv_id, uv_depth, uv_fbo;
    /* llvmpipe: the ids drawn on the CPU (fl_visible_raster.c) from the IBO's indices (fr->indices) */
    int software;                        /* 0 not yet asked, 1 llvmpipe, -1 another GL */
    fl_raster *raster;
    size_t counted;   /* the system memory above, as in the pass's cpu_bytes */
};

/* the pass's cpu_bytes follow what v holds now: the raster, the repacked vertices */
static void account(fl_pass *p, fl_visible *v)
{
    size_t b = sizeof *v + fl_raster_bytes(v->raster) + (size_t)v->packed_n * 12 * sizeof(float) + (size_t)v->rect_cap * sizeof *v->rect;
    p->cpu_bytes = p->cpu_bytes - v->counted + b;
    v->counted = b;
}

static void release_targets(fl_pass *p, fl_visible *v)
{
    GLuint f[4] = {v->fbo_id[0], v->fbo_id[1], v->fbo_shade[0], v->fbo_shade[1]};
    flgl.DeleteFramebuffers(4, f);
    memset(v->fbo_id, 0, sizeof v->fbo_id), memset(v->fbo_shade, 0, sizeof v->fbo_shade);
    GLuint *t[5] = {&v->id[0], &v->depth[0], &v->id[1], &v->depth[1], &v->shaded};
    for (int i = 0; i < 5; i++)
        if (*t[i]) flgl.DeleteTextures(1, t[i]), *t[i] = 0, p->textures--;
    p->gpu_bytes -= (size_t)v->w * (size_t)v->h * 20;
    v->w = v->h = 0;
}

static void release_uv(fl_pass *p, fl_visible *v)
{
    if (v->uv_fbo) flgl.DeleteFramebuffers(1, &v->uv_fbo);
    GLuint *t[2] = {&v->uv_id, &v->uv_depth};
    for (int i = 0; i < 2; i++)
        if (*t[i]) flgl.DeleteTextures(1, t[i]), *t[i] = 0, p->textures--;
    p->gpu_bytes -= (size_t)v->uv_size * (size_t)v->uv_size * 8;
    v->uv_fbo = 0, v->uv_size = 0;
}

void fl_visible_release(fl_pass *p, fl_visible **vp)
{
    fl_visible *v = *vp;
    if (!v) return;
    release_targets(p, v);
    release_uv(p, v);
    fl_raster_free(&v->raster);
    for (int i = 0; i < FL_MAX_LODS; i++) {
        if (v->static_buf[i]) flgl.DeleteBuffers(1, &v->static_buf[i]);
        if (v->tri_buf[i]) flgl.DeleteBuffers(1, &v->tri_buf[i]);
    }
    if (v->packed_buf[0]) flgl.DeleteBuffers(2, v->packed_buf);
    free(v->packed);
    free(v->rect);
    p->cpu_bytes -= v->counted;
    GLuint t[4] = {v->tbo_static, v->tbo_index, v->tbo_displaced[0], v->tbo_displaced[1]};
    flgl.DeleteTextures(4, t);
    free(v);
    *vp = NULL;
}

static fl_status fbo_of(GLuint color, GLuint depth, GLuint *out)
{
    flgl.GenFramebuffers(1, out);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, *out);
    flgl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, color, 0);
    flgl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, depth, 0);
    GLenum s = flgl.CheckFramebufferStatus(GL_FRAMEBUFFER);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    if (s != GL_FRAMEBUFFER_COMPLETE) return fl_fail(FL_E_GL, "GL: visibility framebuffer incomplete (0x%04x)", s);
    return fl_gl_check("visibility framebuffer");
}

static fl_status build_targets(fl_pass *p, fl_visible *v, int w, int h)
{
    release_targets(p, v);
    v->last_valid = v->kept = 0;
    fl_status st = fl_gl_texture_2d(GL_RGBA8, w, h, GL_RGBA, GL_UNSIGNED_BYTE, NULL, 0, &v->shaded);
    for (int i = 0; i < 2 && !st; i++) {
        st = fl_gl_texture_2d(GL_RGBA8, w, h, GL_RGBA, GL_UNSIGNED_BYTE, NULL, 0, &v->id[i]);
        /* 24-bit depth, as the application's: with stencil bits beside it its layout is the CPU's
         * (depth in the top 24 bits), so the upload is a copy, not a conversion through floats */
        if (!st) st = fl_gl_texture_2d(GL_DEPTH24_STENCIL8, w, h, GL_DEPTH_STENCIL, GL_UNSIGNED_INT_24_8, NULL, 0, &v->depth[i]);
    }
    if (st) return st;
    v->w = w, v->h = h;
    p->gpu_bytes += (size_t)w * (size_t)h * 20, p->textures += 5;
    for (int i = 0; i < 2; i++) {   /* (the CPU's ids are written whole into each copy first) */
        v->pending[i][0] = v->pending[i][1] = 0, v->pending[i][2] = w - 1, v->pending[i][3] = h - 1;
        if (!st) st = fbo_of(v->id[i], v->depth[i], &v->fbo_id[i]);
        if (!st) st = fbo_of(v->shaded, v->depth[i], &v->fbo_shade[i]);
    }
    return st;
}

/* This LOD's static attributes, 4 texels per vertex: (uv0, deformation uv), tangent, TEXCOORD_0
 * tangent, (chart id, 0, 0, 0). */
static fl_status build_static(fl_pass *p, fl_visible *v, const fl_frame *fr)
{
    fl_mesh_view m;
    fl_status st = fl_package_lod(fr->pkg, fr->lod, &m);
    if (st) return st;
    size_t nv = m.vertex_count;
    float *t = calloc(nv * 16 + 1, sizeof(float)), *chart = malloc(nv * sizeof(float) + 4);
    if (!t || !chart) { free(t), free(chart); return fl_fail(FL_E_NOMEM, "composition: out of memory (vertex table)"); }
    st = fl_chart_ids(m.vertex_count, m.indices, m.index_count, chart);
    for (size_t i = 0; i < nv && !st; i++) {
        float *o = t + 16 * i;
        o[0] = m.uv0[2 * i], o[1] = m.uv0[2 * i + 1], o[2] = m.deform_uv[2 * i], o[3] = m.deform_uv[2 * i + 1];
        for (int k = 0; k < 4; k++) o[4 + k] = m.tangents[4 * i + k], o[8 + k] = m.tangents_uv0 ? m.tangents_uv0[4 * i + k] : 0.0f;
        o[12] = chart[i];
    }
    if (!st) {
        flgl.GenBuffers(1, &v->static_buf[fr->lod]);
        flgl.BindBuffer(GL_TEXTURE_BUFFER, v->static_buf[fr->lod]);
        flgl.BufferData(GL_TEXTURE_BUFFER, (GLsizeiptr)(nv * 16 * sizeof(float)), t, GL_STATIC_DRAW);
        flgl.BindBuffer(GL_TEXTURE_BUFFER, 0);
        p->gpu_bytes += nv * 16 * sizeof(float);
        st = fl_gl_check("composition: vertex table");
    }
    free(t), free(chart);
    return st;
}

/* This LOD's triangles, one texel each: visible.glsl fetches a triangle's three indices at once */
static fl_status build_triangles(fl_pass *p, fl_visible *v, const fl_frame *fr)
{
    size_t nt = fr->index_count / 3;
    const uint32_t *idx = fr->indices;   /* the draw order: the IBO's (triangles grouped by material) */
    if (!idx) return fl_fail(FL_E_ARGUMENT, "composition: the frame carries no indices");
    uint32_t *t = malloc(nt * 16 + 4);
    if (!t) return fl_fail(FL_E_NOMEM, "composition: out of memory (triangle table)");
    for (size_t i = 0; i < nt; i++) t[4 * i] = idx[3 * i], t[4 * i + 1] = idx[3 * i + 1], t[4 * i + 2] = idx[3 * i + 2], t[4 * i + 3] = 0;
    flgl.GenBuffers(1, &v->tri_buf[fr->lod]);
    flgl.BindBuffer(GL_TEXTURE_BUFFER, v->tri_buf[fr->lod]);
    flgl.BufferData(GL_TEXTURE_BUFFER, (GLsizeiptr)(nt * 16), t, GL_STATIC_DRAW);
    flgl.BindBuffer(GL_TEXTURE_BUFFER, 0);
    p->gpu_bytes += nt * 16;
    free(t);
    return fl_gl_check("composition: triangle table");
}

static void bind_buffer(GLuint prog, const char *name, int unit, GLuint tex, GLenum fmt, GLuint buf)
{
    flgl.ActiveTexture(GL_TEXTURE0 + (GLenum)unit);
    flgl.BindTexture(GL_TEXTURE_BUFFER, tex);
    flgl.TexBuffer(GL_TEXTURE_BUFFER, fmt, buf);
    flgl.Uniform1i(flgl.GetUniformLocation(prog, name), unit);
    flgl.ActiveTexture(GL_TEXTURE0);
}

/* final_visible.frag's material table: slot i = index range i (or fr->material alone); t zeroed */
static int material_rows(const fl_frame *fr, float t[12 * SLOTS])
{
    int n = fr->ranges ? fr->range_count : 1;
    for (int i = 0; i < n && i < SLOTS; i++) {
        const fl_material *m = fr->ranges ? &fr->ranges[i].material : fr->material;
        float *o = t + 12 * i;
        o[0] = m->albedo_tint[0], o[1] = m->albedo_tint[1], o[2] = m->albedo_tint[2], o[3] = m->scatter ? m->f0 : -m->f0;
        o[4] = m->roughness[0], o[5] = m->roughness[1], o[6] = m->lobe_mix, o[7] = m->specular;
        for (int k = 0; k < 4; k++) o[8 + k] = m->albedo_override[k];
    }
    return n;
}

static void material_table(GLuint prog, const fl_frame *fr)
{
    float t[12 * SLOTS] = {0};
    int n = material_rows(fr, t);
    flgl.Uniform4fv(flgl.GetUniformLocation(prog, "u_mat"), 3 * (n < SLOTS ? n : SLOTS), t);
}

/* A visibility buffer's draw: fbo (w × h) cleared to no surface, depth test `func`, prog in use. */
static void begin_ids(GLuint fbo, int w, int h, GLenum func, GLuint prog)
{
    flgl.BindFramebuffer(GL_FRAMEBUFFER, fbo);
    flgl.Viewport(0, 0, w, h);
    flgl.ClearColor(0.0f, 0.0f, 0.0f, 0.0f);
    flgl.ClearDepth(1.0);
    flgl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    flgl.Enable(GL_DEPTH_TEST);
    flgl.DepthFunc(func);
    flgl.UseProgram(prog);
}

static fl_status draw_ids(const fl_frame *fr, GLuint prog)
{
    GLint base = flgl.GetUniformLocation(prog, "u_base");
    if (!fr->ranges) {
        flgl.Uniform1ui(base, 1u);
        return fl_pass_draw_face(fr, prog, fr->view->mvp);
    }
    fl_frame sub = *fr;   /* a model's own parts (issue 11): one draw per material range */
    fl_status st = FL_OK;
    for (int i = 0; i < fr->range_count && i < SLOTS && !st; i++) {
        if (fr->ranges[i].hidden || !fr->ranges[i].count) continue;
        sub.first_index = fr->ranges[i].first, sub.index_count = fr->ranges[i].count;
        flgl.UseProgram(prog);
        flgl.Uniform1ui(base, fr->ranges[i].first / 3u * SLOTS + (unsigned)i + 1u);
        st = fl_pass_draw_face(&sub, prog, fr->view->mvp);
    }
    return st;
}

/* the displaced vertices repacked for visible.glsl: 3 fetches of a native format per vertex, not 6,
 * with TEXCOORD_0 in their 4th components (the colour's lookup then needs no static texel: at
 * quality 0 nothing else reads one), and each one's window position and 1/w under this draw's view
 * made here once, not again per pixel by every pixel of its triangles (~15% of llvmpipe's shading at
 * ICT Medium, 512²): the shader's own arithmetic, u_mvp · (p, 1) in column order (as llvmpipe's, no
 * fused multiply-add), 1/w, (x·(1/w)·½ + ½)·size, so the pixels are the same */
enum { PACKED = 12 };   /* floats per vertex: (position, u0), (normal, v0), (window x, y, 1/w, 0) */
static fl_status pack_vertices(fl_pass *p, fl_visible *v, const fl_frame *fr)
{
    uint32_t n = fr->vertex_count;
    fl_mesh_view m;
    if (!fr->displaced_px || !fr->displaced_nrm) return fl_fail(FL_E_ARGUMENT, "visibility: no CPU-displaced vertices");
    fl_status st = fl_package_lod(fr->pkg, fr->lod, &m);
    if (st) return st;
    if (m.vertex_count != n) return fl_fail(FL_E_ARGUMENT, "visibility: %u displaced vertices for a level of %u", n, m.vertex_count);
    const float *mvp = fr->view->mvp, size[2] = {(float)fr->viewport[2], (float)fr->viewport[3]};
    /* whether any vertex differs from the copy written last */
    int moved = v->packed_lod != fr->lod + 1 || memcmp(v->packed_mvp, mvp, sizeof v->packed_mvp) || memcmp(v->packed_size, size, sizeof size);
    if (v->packed_n < n) {
        free(v->packed);
        p->gpu_bytes -= (size_t)v->packed_n * 2 * PACKED * sizeof(float);
        if (!(v->packed = malloc((size_t)n * PACKED * sizeof(float)))) { v->packed_n = 0; return fl_fail(FL_E_NOMEM, "visibility: out of memory"); }
        v->packed_n = n, p->gpu_bytes += (size_t)n * 2 * PACKED * sizeof(float);
        if (!v->packed_buf[0]) flgl.GenBuffers(2, v->packed_buf);
        for (int k = 0; k < 2; k++) {
            flgl.BindBuffer(GL_TEXTURE_BUFFER, v->packed_buf[k]);
            flgl.BufferData(GL_TEXTURE_BUFFER, (GLsizeiptr)((size_t)n * PACKED * sizeof(float)), NULL, GL_STREAM_DRAW);
        }
        moved = 1;
    }
    for (uint32_t i = 0; i < n; i++) {
        float *o = v->packed + PACKED * (size_t)i;
        const float *a = fr->displaced_px + 3 * (size_t)i, *q = fr->displaced_nrm + 3 * (size_t)i;
        if (!moved && !memcmp(o, a, 12) && !memcmp(o + 4, q, 12)) continue;
        moved = 1;
        o[0] = a[0], o[1] = a[1], o[2] = a[2], o[3] = m.uv0[2 * i], o[4] = q[0], o[5] = q[1], o[6] = q[2], o[7] = m.uv0[2 * i + 1];
        float c[4];
        for (int k = 0; k < 4; k++) c[k] = mvp[k] * a[0] + mvp[4 + k] * a[1] + mvp[8 + k] * a[2] + mvp[12 + k];
        float iw = 1.0f / c[3];
        o[8] = (c[0] * iw * 0.5f + 0.5f) * size[0], o[9] = (c[1] * iw * 0.5f + 0.5f) * size[1], o[10] = iw, o[11] = 0.0f;
    }
    v->packed_lod = fr->lod + 1;
    memcpy(v->packed_mvp, mvp, sizeof v->packed_mvp), memcpy(v->packed_size, size, sizeof size);
    if (!moved) return FL_OK;   /* (held still, or the second pass of a frame: the copy written last holds them) */
    v->packed_slot ^= 1;
    flgl.BindBuffer(GL_TEXTURE_BUFFER, v->packed_buf[v->packed_slot]);
    flgl.BufferSubData(GL_TEXTURE_BUFFER, 0, (GLsizeiptr)((size_t)n * PACKED * sizeof(float)), v->packed);
    flgl.BindBuffer(GL_TEXTURE_BUFFER, 0);
    return fl_gl_check("visibility: vertices");
}

/* the state, this LOD's vertex table and the buffer textures, made on first use */
static fl_status prepare(fl_pass *p, fl_visible **vp, const fl_frame *fr)
{
    if (!*vp && !(*vp = calloc(1, sizeof **vp))) return fl_fail(FL_E_NOMEM, "visibility: out of memory");
    fl_visible *v = *vp;
    fl_status st = v->static_buf[fr->lod] ? FL_OK : build_static(p, v, fr);
    if (!st && !v->tri_buf[fr->lod]) st = build_triangles(p, v, fr);
    if (!st) st = pack_vertices(p, v, fr);
    if (!st && !v->tbo_static) {
        GLuint t[4];
        flgl.GenTextures(4, t);
        v->tbo_static = t[0], v->tbo_index = t[1], v->tbo_displaced[0] = t[2], v->tbo_displaced[1] = t[3];
    }
    return st;
}

/* visible.glsl's inputs on units 0–3: the visibility buffer `ids` (w × h) and the face's buffers */
static void bind_point(GLuint prog, const fl_visible *v, const fl_frame *fr, GLuint ids, int w, int h)
{
    flgl.ActiveTexture(GL_TEXTURE0);
    flgl.BindTexture(GL_TEXTURE_2D, ids);
    flgl.Uniform1i(flgl.GetUniformLocation(prog, "u_id"), 0);
    bind_buffer(prog, "u_tri", 1, v->tbo_index, GL_RGBA32UI, v->tri_buf[fr->lod]);
    bind_buffer(prog, "u_displaced", 2, v->tbo_displaced[v->packed_slot], GL_RGBA32F, v->packed_buf[v->packed_slot]);
    bind_buffer(prog, "u_static", 3, v->tbo_static, GL_RGBA32F, v->static_buf[fr->lod]);
    flgl.Uniform2f(flgl.GetUniformLocation(prog, "u_size"), (float)w, (float)h);
}

/* One quad over the covered pixels (fl_pass_covered_begin, or the caller's depth test: !covered),
 * or over v's boxes, then unbind. */
static fl_status draw_rects(const fl_visible *v, int ox, int oy);
static fl_status draw_covered(int units, const fl_visible *rects, int covered)
{
    if (covered) fl_pass_covered_begin();
    fl_status st = draw_rects(rects, 0, 0);
    if (covered) fl_pass_covered_end();
    for (int u = 1; u <= 3; u++) {
        flgl.ActiveTexture(GL_TEXTURE0 + (GLenum)u);
        flgl.BindTexture(GL_TEXTURE_BUFFER, 0);
    }
    fl_pass_unbind(units);
    return st;
}

/* q grows to hold box b (both x0, y0, x1, y1) */
static void grow_box(int q[4], const int b[4])
{
    q[0] = b[0] < q[0] ? b[0] : q[0], q[1] = b[1] < q[1] ? b[1] : q[1];
    q[2] = b[2] > q[2] ? b[2] : q[2], q[3] = b[3] > q[3] ? b[3] : q[3];
}

static int cpu_raster = 1, cpu_drawn, keep_shading = 1, kept_draws;
int fl_visible_set_keep(int on)
{
    int n = kept_draws;
    keep_shading = on, kept_draws = 0;
    return n;
}

int fl_visible_set_cpu_raster(int on)
{
    int n = cpu_drawn;
    cpu_raster = on, cpu_drawn = 0;
    return n;
}

/* Step 1 on the CPU where the GL is llvmpipe (fl_visible_raster.c): *drawn = 1 and box = the
 * covered pixels when it could, with what changed uploaded into the id and depth textures. */
static fl_status cpu_ids(fl_visible *v, const fl_frame *fr, int w, int h, int *drawn, int box[4])
{
    *drawn = 0;
    if (!v->software) {
        const char *r = (const char *)flgl.GetString(GL_RENDERER);
        v->software = r && strstr(r, "llvmpipe") ? 1 : -1;
    }
    if (!cpu_raster || v->software < 0 || !fr->displaced_px || !fr->indices || fr->lod < 0 || fr->lod >= FL_MAX_LODS || w > 16384 || h > 16384) {
        fl_raster_invalidate(v->raster);   /* the GL draws the whole buffer: what the CPU kept is gone */
        return FL_OK;   /* (its boxes are 16-bit) */
    }
    int dirty[4];
    fl_status st = fl_raster_ids(&v->raster, fr, fr->indices, w, h, drawn, dirty);
    v->ids_moved = dirty[0] <= dirty[2];
    if (!st && !*drawn) fl_raster_invalidate(v->raster);   /* the GL draws it this time */
    if (st || !*drawn) return st;
    fl_raster_box(v->raster, box);
    cpu_drawn++;
    for (int i = 0; i < 2 && dirty[0] <= dirty[2]; i++) {
        int *q = v->pending[i];
        if (q[0] > q[2]) memcpy(q, dirty, sizeof v->pending[i]);
        else grow_box(q, dirty);
    }
    const int *d = v->pending[v->slot];
    if (d[0] > d[2]) return FL_OK;   /* the copy drawn last holds these ids */
    v->slot ^= 1;                     /* (the other one may still be read by the GL) */
    d = v->pending[v->slot];
    size_t at = (size_t)d[1] * (size_t)w + (size_t)d[0];
    int dw = d[2] - d[0] + 1, dh = d[3] - d[1] + 1;
    flgl.PixelStorei(GL_UNPACK_ROW_LENGTH, w);
    flgl.PixelStorei(GL_UNPACK_ALIGNMENT, 4);
    flgl.ActiveTexture(GL_TEXTURE0);
    flgl.BindTexture(GL_TEXTURE_2D, v->id[v->slot]);
    flgl.TexSubImage2D(GL_TEXTURE_2D, 0, d[0], d[1], dw, dh, GL_RGBA, GL_UNSIGNED_BYTE, fl_raster_id_px(v->raster) + at);
    flgl.BindTexture(GL_TEXTURE_2D, v->depth[v->slot]);
    flgl.TexSubImage2D(GL_TEXTURE_2D, 0, d[0], d[1], dw, dh, GL_DEPTH_STENCIL, GL_UNSIGNED_INT_24_8,   /* (stencil unused) */
                       fl_raster_depth_px(v->raster) + at);
    v->pending[v->slot][0] = 1, v->pending[v->slot][2] = 0;
    flgl.BindTexture(GL_TEXTURE_2D, 0);
    flgl.PixelStorei(GL_UNPACK_ROW_LENGTH, 0);
    return fl_gl_check("visibility: upload");
}

/* The ids' boxes per 16 rows of box (rows of 4: llvmpipe's blocks are 4×4). On ICT Medium at
 * 512² the face covers 81k pixels of its box's 124k and these 85k: the copy runs every pixel it is
 * drawn over and the shading every 4×4 block, so both follow. (Narrower spans drawn as quads cost
 * more: llvmpipe shades a block once per triangle that touches it, and each quad's diagonal
 * crosses every block of its rows.) */
static fl_status build_rects(fl_visible *v, const int box[4], int w)
{
    int groups = (box[3] >> 4) - (box[1] >> 4) + 1;
    if (v->rect_cap < groups) {
        void *n = realloc(v->rect, (size_t)groups * sizeof *v->rect);
        if (!n) return fl_fail(FL_E_NOMEM, "visibility: out of memory (spans)");
        v->rect = n, v->rect_cap = groups;
    }
    const uint32_t *id = fl_raster_id_px(v->raster);
    v->rect_n = 0;
    for (int g = box[1] >> 4; g <= box[3] >> 4; g++) {
        int y0 = g * 16 > box[1] ? g * 16 : box[1], y1 = g * 16 + 15 < box[3] ? g * 16 + 15 : box[3];
        int x0 = box[2] + 1, x1 = box[0] - 1;
        for (int y = y0; y <= y1; y++) {   /* the columns outside what the rows above gave */
            const uint32_t *row = id + (size_t)y * (size_t)w;
            int a = box[0], b = box[2];
            while (a < x0 && a <= box[2] && !row[a]) a++;
            if (a < x0 && a <= box[2]) x0 = a;
            while (b > x1 && b >= box[0] && !row[b]) b--;
            if (b > x1 && b >= box[0]) x1 = b;
        }
        if (x0 > x1) continue;
        int *o = v->rect[v->rect_n++];
        o[0] = x0, o[1] = y0, o[2] = x1, o[3] = y1;
    }
    return FL_OK;
}

/* A pass over the viewport at (ox, oy): once, or scissored to each of v's boxes */
static fl_status draw_rects(const fl_visible *v, int ox, int oy)
{
    fl_status st = FL_OK;
    if (!v || !v->rect_n) return fl_gl_quad_draw();
    for (int i = 0; i < v->rect_n && !st; i++) {
        const int *r = v->rect[i];
        flgl.Enable(GL_SCISSOR_TEST);
        flgl.Scissor(ox + r[0], oy + r[1], r[2] - r[0] + 1, r[3] - r[1] + 1);
        st = fl_gl_quad_draw();
    }
    return st;
}

/* Draws after this only where box is (the face's pixels; x0 > x1: no box), at origin (ox, oy). */
static void scissor(const int box[4], int ox, int oy)
{
    if (box[0] > box[2]) { flgl.Disable(GL_SCISSOR_TEST); return; }
    flgl.Enable(GL_SCISSOR_TEST);
    flgl.Scissor(ox + box[0], oy + box[1], box[2] - box[0] + 1, box[3] - box[1] + 1);
}

/* Whether the shading may go straight into the application's framebuffer (FL_DIRECT): its colour
 * is 8-bit unorm, as the shaded texture the copy reads, it has a depth buffer (which rejects the
 * pixels without a surface, at depth 1), and the viewport is at its corner (the 2×2 quads the
 * derivatives follow are the same), so the pixels are the copy's. */
static int direct_target(const fl_frame *fr)
{
    GLint att = GL_NONE, type = 0, red = 0, enc = 0, depth = GL_NONE;
    if (!fr->target_fbo || fr->viewport[0] || fr->viewport[1]) return 0;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, (GLuint)fr->target_fbo);
    flgl.GetIntegerv(GL_DRAW_BUFFER0, &att);
    flgl.GetFramebufferAttachmentParameteriv(GL_DRAW_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_FRAMEBUFFER_ATTACHMENT_OBJECT_TYPE, &depth);
    if (att != GL_COLOR_ATTACHMENT0 || depth == GL_NONE) return 0;
    flgl.GetFramebufferAttachmentParameteriv(GL_DRAW_FRAMEBUFFER, (GLenum)att, GL_FRAMEBUFFER_ATTACHMENT_COMPONENT_TYPE, &type);
    flgl.GetFramebufferAttachmentParameteriv(GL_DRAW_FRAMEBUFFER, (GLenum)att, GL_FRAMEBUFFER_ATTACHMENT_RED_SIZE, &red);
    flgl.GetFramebufferAttachmentParameteriv(GL_DRAW_FRAMEBUFFER, (GLenum)att, GL_FRAMEBUFFER_ATTACHMENT_COLOR_ENCODING, &enc);
    return type == GL_UNSIGNED_NORMALIZED && red == 8 && enc == GL_LINEAR;
}

/* Step 2: final_visible.frag (`prog`) over the covered pixels of v's boxes, straight into the
 * application's framebuffer (direct) or into `shaded` */
static fl_status shade_pixels(const fl_visible *v, const fl_frame *fr, GLuint shade, int direct, int cpu, const int box[4], int w, int h)
{
    if (direct) {
        flgl.BindFramebuffer(GL_FRAMEBUFFER, (GLuint)fr->target_fbo);
        flgl.Viewport(0, 0, w, h);
        flgl.Enable(GL_DEPTH_TEST);   /* in front of what the application drew */
        flgl.DepthFunc(GL_LESS);
        scissor(box, 0, 0);
    } else {
        flgl.BindFramebuffer(GL_FRAMEBUFFER, v->fbo_shade[v->slot]);
        flgl.Viewport(0, 0, w, h);
        if (cpu) scissor(box, 0, 0);
    }
    flgl.UseProgram(shade);
    bind_point(shade, v, fr, v->id[v->slot], w, h);
    fl_pass_bind(shade, "u_color", 4, fr->color_tex);
    fl_pass_bind(shade, "u_scatter", 5, fr->scatter_tex);
    fl_pass_bind(shade, "u_stretch", 6, fr->stretch_tex);
    fl_pass_bind(shade, "u_irradiance", 7, fr->irradiance_tex);
    fl_pass_shadow_uniforms(shade, fr, 8);
    fl_pass_surface_uniforms(shade, fr, 9);
    fl_pass_lights(shade, fr);
    material_table(shade, fr);
    flgl.Uniform1f(flgl.GetUniformLocation(shade, "u_exposure"), fr->opt->exposure);
    if (direct) {
        fl_pass_bind(shade, "u_depth", 9 + FL_SURFACE_UNITS, v->depth[v->slot]);
        return draw_covered(10 + FL_SURFACE_UNITS, v, 0);
    }
    return draw_covered(9 + FL_SURFACE_UNITS, v, 1);
}

/* The shading's inputs this draw (CPU-drawn ids): 0 where a texture's content has no number */
static int shading_inputs(const fl_visible *v, const fl_frame *fr, int w, int h, shade_inputs *in)
{
    memset(in, 0, sizeof *in);
    if (!fr->displaced_gen || (fr->shadow_tex && !fr->shadow_gen) || ((fr->irradiance_tex || fr->scatter_tex) && !fr->irradiance_gen))
        return 0;
    in->epoch = fl_gl_epoch, in->displaced_gen = fr->displaced_gen, in->shadow_gen = fr->shadow_gen;
    in->irradiance_gen = fr->irradiance_gen, in->surface_flags = fr->surface_flags;
    in->w = w, in->h = h, in->lod = fr->lod, in->slot = v->slot;
    const GLuint t[9] = {fr->color_tex, fr->scatter_tex, fr->stretch_tex, fr->irradiance_tex, fr->shadow_tex, fr->normal_tex,
                         fr->wrinkle_compress_tex, fr->wrinkle_stretch_tex, fr->wrinkle_s_tex};
    memcpy(in->tex, t, sizeof t);
    in->opt = *fr->opt, in->view = *fr->view;
    memcpy(in->light_vp, fr->light_vp, sizeof in->light_vp);
    in->wrinkle_gain = fr->wrinkle_gain;
    material_rows(fr, in->mat);
    return 1;
}

fl_status fl_visible_compose(fl_pass *p, fl_visible **vp, fl_frame *fr)
{
    int w = fr->viewport[2], h = fr->viewport[3];
    if (w < 1 || h < 1) return FL_OK;
    fl_status st = prepare(p, vp, fr);
    fl_visible *v = *vp;
    if (!st && (v->w != w || v->h != h)) st = build_targets(p, v, w, h);
    if (st) return st;
    /* 1: ids and depth (on the CPU under llvmpipe, then only the ids' boxes per 16 rows are shaded and copied) */
    int cpu = 0, box[4] = {1, 1, 0, 0};
    st = cpu_ids(v, fr, w, h, &cpu, box);
    account(p, v);
    if (st) return st;
    if (cpu && box[0] > box[2]) return FL_OK;   /* nothing of the face in view */
    /* Where the CPU drew the ids, the shading goes straight into the application's framebuffer
     * when its format allows: no copy pass, and no pass that samples what the one before drew
     * (llvmpipe waits for that draw to finish, so the CPU could not run ahead). A face at rest (the
     * inputs are the last draw's) is shaded into `shaded` once and then only copied. */
    shade_inputs in;
    int known = shading_inputs(v, fr, w, h, &in) && cpu && keep_shading;
    int held = known && !v->ids_moved && v->last_valid && !memcmp(&in, &v->last, sizeof in);
    if (!held) v->last = in, v->last_valid = known, v->kept = 0;
    int reuse = held && v->kept, depth_target = cpu && direct_target(fr), direct = depth_target && !held;
    char head[96], defines[192];
    GLuint id_prog = 0, shade = 0;
    snprintf(head, sizeof head, "FL_SLOTS %d", SLOTS);
    if (!cpu) st = fl_pass_face_variant(fr, &v->id_prog, "visibility", "visible.frag", head, &id_prog);
    snprintf(head, sizeof head, "FL_GRADS\nFL_SLOTS %d\nFL_SCATTER_ON %d\nFL_DEBUG %d\nFL_DIRECT %d", SLOTS, fr->scatter_tex ? 1 : 0,
             (int)fr->opt->debug, direct);
    fl_pass_state_defines(fr, head, defines, sizeof defines);
    if (!st && !reuse) st = fl_pass_program_variant(&v->shade_prog, 0, "final (visibility)", "quad.vert", "final_visible.frag", defines, &shade);
    if (!st && !direct && depth_target) st = fl_gl_cached_variant(&v->copy_depth, "visibility copy", "quad.vert", "visible_copy.frag", "FL_DEPTH_TARGET");
    else if (!st && !direct) st = fl_gl_cached(&v->copy, "visibility copy", "quad.vert", "visible_copy.frag");
    if (st) return st;
    if (!cpu) {
        begin_ids(v->fbo_id[v->slot], w, h, GL_LESS, id_prog);
        if ((st = draw_ids(fr, id_prog))) return st;
    }
    if (!reuse) v->rect_n = 0;   /* (reused: the boxes of the same ids) */
    if (cpu && !reuse && (st = build_rects(v, box, w))) return st;
    GLint scissor_on = 0, scissor_box[4];
    flgl.GetIntegerv(GL_SCISSOR_TEST, &scissor_on);
    flgl.GetIntegerv(GL_SCISSOR_BOX, scissor_box);
    /* 2: shade the covered pixels (reused: the picture is in `shaded`) */
    if (!reuse) st = shade_pixels(v, fr, shade, direct, cpu, box, w, h);
    else kept_draws++;
    if (!st && held) v->kept = 1;
    if (st || direct) {
        if (scissor_on) flgl.Enable(GL_SCISSOR_TEST);
        else flgl.Disable(GL_SCISSOR_TEST);
        flgl.Scissor(scissor_box[0], scissor_box[1], scissor_box[2], scissor_box[3]);
        return st ? st : fl_gl_check("composition (visibility, direct)");
    }
    /* 3: into the application's framebuffer */
    flgl.BindFramebuffer(GL_FRAMEBUFFER, (GLuint)fr->target_fbo);
    flgl.Viewport(fr->viewport[0], fr->viewport[1], w, h);
    if (cpu) scissor(box, fr->viewport[0], fr->viewport[1]);
    GLuint cp = depth_target ? v->copy_depth.id : v->copy.id;
    flgl.Enable(GL_DEPTH_TEST);   /* in front of what the application drew */
    flgl.DepthFunc(GL_LESS);
    flgl.UseProgram(cp);
    fl_pass_bind(cp, "u_shaded", 0, v->shaded);
    fl_pass_bind(cp, "u_depth", 1, v->depth[v->slot]);
    flgl.Uniform2i(flgl.GetUniformLocation(cp, "u_origin"), fr->viewport[0], fr->viewport[1]);
    st = draw_rects(v, fr->viewport[0], fr->viewport[1]);
    fl_pass_unbind(2);
    if (scissor_on) flgl.Enable(GL_SCISSOR_TEST);
    else flgl.Disable(GL_SCISSOR_TEST);
    flgl.Scissor(scissor_box[0], scissor_box[1], scissor_box[2], scissor_box[3]);
    return st ? st : fl_gl_check("composition (visibility)");
}

/* The texture-space visibility buffer for this LOD at size², drawn once (every triangle at its
 * deformation UV, the last drawn staying, as the irradiance pass draws them). */
static fl_status build_uv(fl_pass *p, fl_visible *v, const fl_frame *fr, int size)
{
    release_uv(p, v);
    fl_status st = fl_gl_texture_2d(GL_RGBA8, size, size, GL_RGBA, GL_UNSIGNED_BYTE, NULL, 0, &v->uv_id);
    if (!st) st = fl_gl_texture_2d(GL_DEPTH_COMPONENT24, size, size, GL_DEPTH_COMPONENT, GL_UNSIGNED_INT, NULL, 0, &v->uv_depth);
    if (st) return st;
    v->uv_size = size, v->uv_lod = fr->lod;
    p->gpu_bytes += (size_t)size * (size_t)size * 8, p->textures += 2;
    if ((st = fbo_of(v->uv_id, v->uv_depth, &v->uv_fbo))) return st;
    char head[64];
    GLuint prog = 0;
    snprintf(head, sizeof head, "FL_SLOTS %d\nFL_TEXSPACE", SLOTS);
    if ((st = fl_pass_face_variant(fr, &v->id_prog, "visibility (texture space)", "visible.frag", head, &prog))) return st;
    begin_ids(v->uv_fbo, size, size, GL_ALWAYS, prog);
    flgl.Uniform1ui(flgl.GetUniformLocation(prog, "u_base"), 1u);
    fl_frame all = *fr;
    all.first_index = 0;
    st = fl_pass_draw_face(&all, prog, fr->view->mvp);
    flgl.DepthFunc(GL_LESS);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    return st ? st : fl_gl_check("visibility (texture space)");
}

fl_status fl_visible_irradiance(fl_pass *p, fl_visible **vp, fl_frame *fr, GLuint prog, GLuint fbo, int size, GLuint *coverage)
{
    fl_status st = prepare(p, vp, fr);
    fl_visible *v = *vp;
    if (!st && (v->uv_size != size || v->uv_lod != fr->lod || !v->uv_fbo)) st = build_uv(p, v, fr, size);
    if (st) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, fbo);
    flgl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, v->uv_depth, 0);
    flgl.Viewport(0, 0, size, size);
    flgl.ClearColor(0.0f, 0.0f, 0.0f, 0.0f);
    flgl.Clear(GL_COLOR_BUFFER_BIT);
    flgl.UseProgram(prog);
    bind_point(prog, v, fr, v->uv_id, size, size);
    *coverage = v->uv_depth;
    account(p, v);
    return draw_covered(4, NULL, 1);   /* the caller bound its textures from unit 4 */
}
