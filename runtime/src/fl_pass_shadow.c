/* fl_pass_shadow.c: variance shadow map (Donnelly & Lauritzen) from the key light. The
 * displaced face is drawn with an orthographic projection along the light, fitted to its
 * bounds, into RG32F moments (depth, depth²); a separable Gaussian blurs them; shadow.glsl
 * reads them with the Chebyshev bound and light-bleeding reduction (fl_vsm_visibility here
 * is the CPU reference). The face shadows itself: nose on cheek, brow on eyelid; the parts
 * (eyes, teeth, tongue, mouth cavity) are drawn into it too, so the mouth's roof and lips
 * darken the teeth and tongue inside. Under llvmpipe, with the face displaced on the CPU, the
 * map comes from the CPU raster, face and parts, and is blurred in C (cpu_map below): the GL only
 * receives the blurred map. */
#include "fl_pass.h"
#include "fl_threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct shadow_state {
    int size;
    GLuint moments, tmp, depth_rb, fbo_map, fbo_draw, fbo_tmp, fbo_back;   /* fbo_map: the moments alone; fbo_draw: + depth_rb (the GL's draw) */
    fl_gl_cached_program depth[2], blur, part_depth;
    int blur_size;   /* the map size the blur program's taps were built for */
    /* the parts' boxes in their own space (lo xyz, hi xyz), found once */
    int part_boxes;
    float part_box[FL_MAX_PARTS][6];
    /* what the map was last drawn from (the CPU path): the same again is the same map */
    int kept;
    float kept_vp[16], kept_parts[16 * FL_MAX_PARTS];
    unsigned kept_displaced;   /* fr->displaced_gen of the vertices drawn */
    uint32_t kept_nv, kept_first, kept_count;
    int kept_lod, kept_part_count, kept_size;
    const void *kept_ranges;
    unsigned gen;   /* counts the maps drawn (fr->shadow_gen) */
    /* the CPU path's blur: the moments (rastered or read back), after the horizontal step, after the vertical */
    float *cpu_buf;
    size_t cpu_room;   /* floats */
    const float *out;  /* the blurred box in cpu_buf (fr->shadow_px), NULL: not there */
    int out_box[4];
    /* where the map may differ from the clear (1, 1): outside this box it is the clear (map_known = 0: not known) */
    int map_box[4], map_known;
    /* the face's and parts' depths on the CPU (llvmpipe) */
    fl_raster *raster;
    size_t raster_bytes;
} shadow_state;

float fl_vsm_visibility(float m1, float m2, float t, float min_variance, float bleed)
{
    t -= FL_VSM_BIAS;   /* as shadow.glsl */
    if (t <= m1) return 1.0f;
    float var = m2 - m1 * m1;
    if (var < min_variance) var = min_variance;
    float d = t - m1, p = var / (var + d * d);
    p = (p - bleed) / (1.0f - bleed);
    return p < 0.0f ? 0.0f : p > 1.0f ? 1.0f : p;
}

/* Blur width: about 1/400 of the map per sigma, whatever its resolution. */
static float blur_sigma(int size) { return (float)size / 400.0f; }
#define FL_VSM_MAX_RADIUS 63   /* taps each side (sigma 20 texels: an 8192² map needs 52) */

/* lo/hi grown to hold point p (model space) in the light's x, y */
static inline void light_grow(const float *vp, const float p[3], float lo[2], float hi[2])
{
    for (int a = 0; a < 2; a++) {
        float v = vp[a] * p[0] + vp[4 + a] * p[1] + vp[8 + a] * p[2] + vp[12 + a];
        if (v < lo[a]) lo[a] = v;
        if (v > hi[a]) hi[a] = v;
    }
}

/* lo/hi grown by the 8 corners of box b (lo xyz, hi xyz), placed by the column-major matrix m (NULL: none) */
static void light_grow_box(const float *vp, const float b[6], const float *m, float lo[2], float hi[2])
{
    for (int c = 0; c < 8; c++) {
        float p[3] = {b[(c & 1) ? 3 : 0], b[(c & 2) ? 4 : 1], b[(c & 4) ? 5 : 2]}, q[3];
        for (int k = 0; k < 3 && m; k++) q[k] = m[k] * p[0] + m[4 + k] * p[1] + m[8 + k] * p[2] + m[12 + k];
        light_grow(vp, m ? q : p, lo, hi);
    }
}

/* Where the CPU displaced the face: the light-space box of its vertices and of the parts drawn
 * with it (their own boxes at their matrices), much tighter than the bounds' corners (ICT
 * Medium at 1024²: 212k texels, not 665k). 0: not known here (the GL displaced it). */
static int drawn_box(shadow_state *s, const fl_frame *fr, float lo[2], float hi[2])
{
    if (!fr->cpu_displaced || !fr->displaced_px || !fr->vertex_count) return 0;
    lo[0] = lo[1] = 1e30f, hi[0] = hi[1] = -1e30f;
    for (uint32_t i = 0; i < fr->vertex_count; i++) light_grow(fr->light_vp, fr->displaced_px + 3 * (size_t)i, lo, hi);
    if (!fr->parts || !fr->part_matrices) return 1;
    int n = fl_package_part_count(fr->pkg);
    if (n > FL_MAX_PARTS) n = FL_MAX_PARTS;
    if (!s->part_boxes) {
        for (int i = 0; i < n; i++) {
            fl_mesh_view m;
            float *b = s->part_box[i];
            b[0] = b[1] = b[2] = 1e30f, b[3] = b[4] = b[5] = -1e30f;
            if (fl_package_part_mesh(fr->pkg, i, &m)) return 0;
            for (size_t v = 0; v < m.vertex_count; v++)
                for (int k = 0; k < 3; k++) {
                    float x = m.positions[3 * v + (size_t)k];
                    if (x < b[k]) b[k] = x;
                    if (x > b[k + 3]) b[k + 3] = x;
                }
        }
        s->part_boxes = 1;
    }
    for (int i = 0; i < n && i < fr->part_count; i++)
        if (s->part_box[i][0] <= s->part_box[i][3]) light_grow_box(fr->light_vp, s->part_box[i], fr->part_matrices + 16 * i, lo, hi);
    return 1;
}

/* The texels the face can cover in the light's view: the light-space box of the corners of its
 * bounds (lod 0 grown by the largest displacement), or the tighter drawn_box, grown by `margin`
 * texels, clipped to the map (x0, y0, x1, y1 inclusive). The blur runs there only: no lookup
 * reads outside it. */
static void footprint(shadow_state *s, const fl_frame *fr, int size, int margin, int box[4])
{
    float lo[2] = {1e30f, 1e30f}, hi[2] = {-1e30f, -1e30f};
    if (!drawn_box(s, fr, lo, hi)) light_grow_box(fr->light_vp, fr->bounds, NULL, lo, hi);
    for (int a = 0; a < 2; a++) {
        int l = (int)floorf((lo[a] * 0.5f + 0.5f) * (float)size) - margin, h = (int)ceilf((hi[a] * 0.5f + 0.5f) * (float)size) + margin;
        box[a] = l < 0 ? 0 : l;
        box[a + 2] = h > size - 1 ? size - 1 : h;
    }
}

static void release(fl_pass *p)
{
    shadow_state *s = p->state;
    s->kept = s->map_known = 0, s->out = NULL;
    GLuint f[4] = {s->fbo_map, s->fbo_draw, s->fbo_tmp, s->fbo_back};
    flgl.DeleteFramebuffers(4, f);
    if (s->depth_rb) flgl.DeleteRenderbuffers(1, &s->depth_rb), p->gpu_bytes -= (size_t)s->size * (size_t)s->size * 4;
    fl_pass_texture_free(p, GL_RG32F, s->size, s->size, &s->moments);
    fl_pass_texture_free(p, GL_RG32F, s->size, s->size, &s->tmp);
    s->fbo_map = s->fbo_draw = s->fbo_tmp = s->fbo_back = s->depth_rb = 0;
}

static fl_status build(fl_pass *p, fl_frame *fr)
{
    shadow_state *s = p->state;
    release(p);
    s->size = fr->opt->shadow_size;
    fl_status st = fl_pass_texture(p, GL_RG32F, s->size, s->size, 1, &s->moments);
    if (!st) st = fl_pass_fbo(&s->moments, 1, s->size, s->size, NULL, &s->fbo_map);
    return st;
}

/* The GL's draw target (the moments + a depth renderbuffer), made at its first draw: the CPU raster
 * (llvmpipe) needs neither (4 MB at 1024²). */
static fl_status build_gl_draw(fl_pass *p)
{
    shadow_state *s = p->state;
    if (s->fbo_draw) return FL_OK;
    fl_status st = fl_pass_fbo(&s->moments, 1, s->size, s->size, &s->depth_rb, &s->fbo_draw);
    if (!st) p->gpu_bytes += (size_t)s->size * (size_t)s->size * 4;   /* the depth renderbuffer */
    return st;
}

/* The GL blur's targets (its horizontal step's result, the map as the vertical step's target),
 * made at its first run: the CPU path's blur (llvmpipe) needs neither (8 MB at 1024²). */
static fl_status build_gl_blur(fl_pass *p)
{
    shadow_state *s = p->state;
    fl_status st = s->tmp ? FL_OK : fl_pass_texture(p, GL_RG32F, s->size, s->size, 0, &s->tmp);
    if (!st && !s->fbo_tmp) st = fl_pass_fbo(&s->tmp, 1, s->size, s->size, NULL, &s->fbo_tmp);
    if (!st) st = fl_pass_fbo(&s->moments, 1, s->size, s->size, NULL, &s->fbo_back);
    return st;
}

static fl_status resize(fl_pass *p, fl_frame *fr)
{
    shadow_state *s = p->state;
    if (s->size == fr->opt->shadow_size) return FL_OK;
    return build(p, fr);
}

/* Orthographic light projection: x, y across the light, z along it, the bounds' sphere → [−1, 1]. */
void fl_shadow_light_matrix(const float bounds[6], const float light[3], const float up_hint[3], float out[16])
{
    float c[3], r = 0.0f, l[3] = {light[0], light[1], light[2]};
    for (int i = 0; i < 3; i++) {
        c[i] = 0.5f * (bounds[i] + bounds[i + 3]);
        float e = 0.5f * (bounds[i + 3] - bounds[i]);
        r += e * e;
    }
    r = sqrtf(r) * 1.02f;
    float ll = sqrtf(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
    for (int i = 0; i < 3; i++) l[i] /= ll;
    float u[3] = {up_hint[0], up_hint[1], up_hint[2]};
    if (fabsf(u[0] * l[0] + u[1] * l[1] + u[2] * l[2]) > 0.95f) u[0] = l[1], u[1] = l[2], u[2] = l[0];
    float x[3] = {u[1] * l[2] - u[2] * l[1], u[2] * l[0] - u[0] * l[2], u[0] * l[1] - u[1] * l[0]};
    float xl = sqrtf(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (int i = 0; i < 3; i++) x[i] /= xl;
    float y[3] = {l[1] * x[2] - l[2] * x[1], l[2] * x[0] - l[0] * x[2], l[0] * x[1] - l[1] * x[0]};
    /* depth grows away from the light: z = −l·(p − c) / r */
    const float *rows[3] = {x, y, l};
    float sgn[3] = {1.0f, 1.0f, -1.0f};
    memset(out, 0, 16 * sizeof(float));
    for (int row = 0; row < 3; row++) {
        float d = 0.0f;
        for (int k = 0; k < 3; k++) out[k * 4 + row] = sgn[row] * rows[row][k] / r, d += rows[row][k] * c[k];
        out[12 + row] = -sgn[row] * d / r;
    }
    out[15] = 1.0f;
}

/* The blur's program for this map size: radius and tap weights compiled in (a constant loop
 * llvmpipe unrolls; weights printed exactly, %.9e), rebuilt when the size changes. */
/* The blur's taps for a map of `size`: radius r, w[k] for |k| ≤ r, normalised over the 2r + 1 */
static int blur_weights(int size, float w[FL_VSM_MAX_RADIUS + 1])
{
    float sigma = blur_sigma(size), wsum = 0.0f;
    int r = (int)ceilf(2.5f * sigma);
    if (r > FL_VSM_MAX_RADIUS) r = FL_VSM_MAX_RADIUS;
    for (int k = 0; k <= r; k++) w[k] = expf(-0.5f * (float)(k * k) / (sigma * sigma)), wsum += (k ? 2.0f : 1.0f) * w[k];
    for (int k = 0; k <= r; k++) w[k] /= wsum;
    return r;
}

static fl_status blur_program(shadow_state *s, int *radius)
{
    float w[FL_VSM_MAX_RADIUS + 1];
    int r = blur_weights(s->size, w);
    *radius = r;
    if (s->blur.id && s->blur.epoch == fl_gl_epoch && s->blur_size == s->size) return FL_OK;
    if (s->blur.id && s->blur.epoch == fl_gl_epoch) flgl.DeleteProgram(s->blur.id);
    s->blur.id = 0;
    /* each tap: ", " and "%.9e" (at most 15 characters for a weight in (0, 1]) */
    char defines[48 + 18 * (FL_VSM_MAX_RADIUS + 1)];
    size_t n = (size_t)snprintf(defines, sizeof defines, "FL_VSM_RADIUS %d\nFL_VSM_WEIGHTS ", r);
    for (int k = 0; k <= r && n < sizeof defines; k++)
        n += (size_t)snprintf(defines + n, sizeof defines - n, "%s%.9e", k ? ", " : "", w[k]);
    if (n >= sizeof defines) return fl_fail(FL_E_GL, "vsm blur: %d taps do not fit the shader's defines", r + 1);
    fl_status st = fl_gl_cached_variant(&s->blur, "vsm blur", "quad.vert", "vsm_blur.frag", defines);
    if (!st) s->blur_size = s->size;
    return st;
}

/* ---- the CPU path's blur: the same taps in C (vsm_blur.frag's sums, in its order) --------------- */
typedef struct vsm_job {
    int size, r, x0, x1;          /* the map; radius; the columns blurred */
    const float *w;               /* w[|k|] */
    const float *src;             /* rows of (x1 - x0 + 1 + 2r) RG texels: columns x0 - r .. x1 + r, edge-clamped */
    float *dst;                   /* rows of (x1 - x0 + 1) RG texels */
    int src_y0, dst_y0;           /* the map rows of src's and dst's first rows */
    int vertical;
} vsm_job;

typedef float vsm_v4 __attribute__((vector_size(16)));   /* 4 floats: 2 RG texels */
static inline vsm_v4 ld4(const float *p) { vsm_v4 v; memcpy(&v, p, sizeof v); return v; }

/* Each output float sums its 2r + 1 taps in the shader's order (k = −r..r), several at a time: the
 * same bits as one at a time. Here floats [i0, n) of one row, 4 at a time, then one at a time
 * (not inlined into the AVX-512 rows, where a compiler that contracts a·b + c would fuse them). */
__attribute__((noinline)) static void vsm_row(const vsm_job *j, int row, int i0)
{
    const int n = 2 * (j->x1 - j->x0 + 1), pitch = j->vertical ? n : n + 4 * j->r, r = j->r;
    const int n4 = i0 + ((n - i0) & ~3);
    float *o = j->dst + (size_t)row * n;
    if (!j->vertical) {   /* along x: src row `row`, shifted by the taps */
        const float *in = j->src + (size_t)row * pitch + 2 * r;
        for (int i = i0; i < n4; i += 4) {
            vsm_v4 sum = {0};
            for (int k = -r; k <= r; k++) sum += j->w[k < 0 ? -k : k] * ld4(in + i + 2 * k);
            memcpy(o + i, &sum, sizeof sum);
        }
        for (int i = n4; i < n; i++) {
            float sum = 0.0f;
            for (int k = -r; k <= r; k++) sum += j->w[k < 0 ? -k : k] * in[i + 2 * k];
            o[i] = sum;
        }
        return;
    }
    int y = j->dst_y0 + row;   /* along y: src rows y + k, clamped to the map */
    for (int i = i0; i < n; i++) o[i] = 0.0f;
    for (int k = -r; k <= r; k++) {
        int q = y + k < 0 ? 0 : y + k > j->size - 1 ? j->size - 1 : y + k;
        const float *in = j->src + (size_t)(q - j->src_y0) * pitch, wk = j->w[k < 0 ? -k : k];
        for (int i = i0; i < n4; i += 4) {
            vsm_v4 v = ld4(o + i) + wk * ld4(in + i);
            memcpy(o + i, &v, sizeof v);
        }
        for (int i = n4; i < n; i++) o[i] += wk * in[i];
    }
}

static void vsm_rows(void *ctx, int b, int e)
{
    for (int row = b; row < e; row++) vsm_row(ctx, row, 0);
}

#if defined(__x86_64__) && defined(__GNUC__)
/* The same with 16 floats (8 RG texels) at a time where the CPU has AVX-512: separate multiplies
 * and adds (intrinsics: no compiler fuses them) */
#include <immintrin.h>
__attribute__((target("avx512f"))) static void vsm_rows_avx512(void *ctx, int b, int e)
{
    const vsm_job *j = ctx;
    const int n = 2 * (j->x1 - j->x0 + 1), pitch = j->vertical ? n : n + 4 * j->r, r = j->r, n16 = n & ~15;
    for (int row = b; row < e; row++) {
        float *o = j->dst + (size_t)row * n;
        if (!j->vertical) {
            const float *in = j->src + (size_t)row * pitch + 2 * r;
            for (int i = 0; i < n16; i += 16) {
                __m512 sum = _mm512_setzero_ps();
                for (int k = -r; k <= r; k++) sum = _mm512_add_ps(sum, _mm512_mul_ps(_mm512_set1_ps(j->w[k < 0 ? -k : k]), _mm512_loadu_ps(in + i + 2 * k)));
                _mm512_storeu_ps(o + i, sum);
            }
        } else {
            int y = j->dst_y0 + row;
            for (int i = 0; i < n16; i++) o[i] = 0.0f;
            for (int k = -r; k <= r; k++) {
                int q = y + k < 0 ? 0 : y + k > j->size - 1 ? j->size - 1 : y + k;
                const float *in = j->src + (size_t)(q - j->src_y0) * pitch, wk = j->w[k < 0 ? -k : k];
                for (int i = 0; i < n16; i += 16)
                    _mm512_storeu_ps(o + i, _mm512_add_ps(_mm512_loadu_ps(o + i), _mm512_mul_ps(_mm512_set1_ps(wk), _mm512_loadu_ps(in + i))));
            }
        }
        vsm_row(j, row, n16);
    }
}

static int vsm_scalar = 0;
int fl_vsm_set_scalar(int on) { int was = vsm_scalar; vsm_scalar = on; return was; }

static fl_task_fn vsm_kernel(void)
{
    static int have = -1;
    if (have < 0) __builtin_cpu_init(), have = __builtin_cpu_supports("avx512f") ? 1 : 0;
    return have && !vsm_scalar ? vsm_rows_avx512 : vsm_rows;
}
#else
int fl_vsm_set_scalar(int on) { (void)on; return 1; }
static fl_task_fn vsm_kernel(void) { return vsm_rows; }
#endif

/* The blurred box b (out: its rows side by side) into the map; the rest of where the map last
 * differed from the clear is cleared (scissored: only those texels), so the whole map is what the
 * GL's clear + blur leaves. The upload goes first: it need not wait for the clears. */
static void upload_map(shadow_state *s, const float *out, const int b[4])
{
    flgl.BindTexture(GL_TEXTURE_2D, s->moments);
    flgl.PixelStorei(GL_UNPACK_ALIGNMENT, 4);
    flgl.TexSubImage2D(GL_TEXTURE_2D, 0, b[0], b[1], b[2] - b[0] + 1, b[3] - b[1] + 1, GL_RG, GL_FLOAT, out);
    flgl.BindTexture(GL_TEXTURE_2D, 0);
    int u[4] = {0, 0, s->size - 1, s->size - 1};
    if (s->map_known) memcpy(u, s->map_box, sizeof u);
    if (u[0] <= u[2]) {
        const int strip[4][4] = {{u[0], u[1], u[2], b[1] - 1}, {u[0], b[3] + 1, u[2], u[3]},   /* below, above b */
                                 {u[0], b[1], b[0] - 1, b[3]}, {b[2] + 1, b[1], u[2], b[3]}};  /* left, right of b */
        flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo_map);
        flgl.ClearColor(1.0f, 1.0f, 0.0f, 0.0f);
        flgl.Enable(GL_SCISSOR_TEST);
        for (int i = 0; i < 4; i++) {
            int x0 = strip[i][0] > u[0] ? strip[i][0] : u[0], y0 = strip[i][1] > u[1] ? strip[i][1] : u[1];
            int x1 = strip[i][2] < u[2] ? strip[i][2] : u[2], y1 = strip[i][3] < u[3] ? strip[i][3] : u[3];
            if (x0 > x1 || y0 > y1) continue;
            flgl.Scissor(x0, y0, x1 - x0 + 1, y1 - y0 + 1);
            flgl.Clear(GL_COLOR_BUFFER_BIT);
        }
        flgl.Disable(GL_SCISSOR_TEST);
    }
    memcpy(s->map_box, b, sizeof s->map_box), s->map_known = 1;
}

/* box[0]: the horizontal step's texels, box[1] the vertical's (as the GL blur): the moments of box[0]
 * ± r columns from the CPU raster (rastered) or read back from the GL's draw, blurred in C on the
 * face's threads, box[1] written into the map. */
static fl_status blur_cpu(fl_pass *p, fl_frame *fr, int r, const float *w, int box[2][4], int rastered)
{
    shadow_state *s = p->state;
    const int x0 = box[1][0], x1 = box[1][2], cols = x1 - x0 + 1, hy0 = box[0][1], hrows = box[0][3] - box[0][1] + 1;
    const int vy0 = box[1][1], vrows = box[1][3] - box[1][1] + 1, rx0 = x0 - r < 0 ? 0 : x0 - r;
    const int rx1 = x1 + r > s->size - 1 ? s->size - 1 : x1 + r, rcols = rx1 - rx0 + 1, pcols = cols + 2 * r;
    s->out = NULL;
    if (cols <= 0 || hrows <= 0 || vrows <= 0) return FL_OK;
    size_t need = 2 * ((size_t)pcols * hrows + (size_t)cols * hrows + (size_t)cols * vrows);
    if (need > s->cpu_room) {
        float *b = realloc(s->cpu_buf, need * sizeof(float));
        if (!b) return fl_fail(FL_E_NOMEM, "shadow pass: out of memory (%zu floats for the blur)", need);
        p->cpu_bytes += (need - s->cpu_room) * sizeof(float);
        s->cpu_buf = b, s->cpu_room = need;
    }
    float *pad = s->cpu_buf, *tmp = pad + 2 * (size_t)pcols * hrows, *out = tmp + 2 * (size_t)cols * hrows;
    /* straight into the rows of pad (columns x0 - r ..), then the columns past the map's edge
     * take its edge texel (texelFetch's clamp) */
    const int lead = rx0 - (x0 - r), trail = (x1 + r) - rx1;
    if (rastered) {
        const int rb[4] = {rx0, hy0, rx1, hy0 + hrows - 1};
        fl_raster_moments(s->raster, rb, (size_t)pcols, fr->pool, pad + 2 * lead);
    } else {
        flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo_map);
        flgl.ReadBuffer(GL_COLOR_ATTACHMENT0);
        flgl.PixelStorei(GL_PACK_ALIGNMENT, 4);
        flgl.PixelStorei(GL_PACK_ROW_LENGTH, pcols);
        flgl.ReadPixels(rx0, hy0, rcols, hrows, GL_RG, GL_FLOAT, pad + 2 * lead);
        flgl.PixelStorei(GL_PACK_ROW_LENGTH, 0);
        fl_status st = fl_gl_check("shadow pass: read back");
        if (st) return st;
    }
    for (int y = 0; y < hrows && (lead || trail); y++) {
        float *row = pad + 2 * (size_t)y * pcols;
        for (int c = 0; c < lead; c++) row[2 * c] = row[2 * lead], row[2 * c + 1] = row[2 * lead + 1];
        for (int c = pcols - trail; c < pcols; c++) row[2 * c] = row[2 * (pcols - trail - 1)], row[2 * c + 1] = row[2 * (pcols - trail - 1) + 1];
    }
    vsm_job h = {s->size, r, x0, x1, w, pad, tmp, hy0, hy0, 0};
    fl_threads_run(fr->pool, hrows, 8, vsm_kernel(), &h);
    vsm_job v = {s->size, r, x0, x1, w, tmp, out, hy0, vy0, 1};
    fl_threads_run(fr->pool, vrows, 8, vsm_kernel(), &v);
    upload_map(s, out, box[1]);
    s->out = out, memcpy(s->out_box, box[1], sizeof s->out_box);
    return fl_gl_check("shadow pass: CPU blur");
}

/* The map depends on the light, the displaced vertices (named by fr->displaced_gen), the draw's
 * triangles and the parts' matrices: where the CPU displaced the face and none of them changed since
 * the last draw, the map it holds is this one (a held face under a still light). */
static int unchanged(const shadow_state *s, const fl_frame *fr)
{
    int np = fr->parts && fr->part_matrices ? fr->part_count : 0;
    return s->kept && fr->cpu_displaced && fr->displaced_gen && s->kept_displaced == fr->displaced_gen && s->kept_size == s->size && s->kept_lod == fr->lod &&
           s->kept_nv == fr->vertex_count && s->kept_first == fr->first_index && s->kept_count == fr->index_count &&
           s->kept_ranges == (const void *)fr->ranges && s->kept_part_count == np && !memcmp(s->kept_vp, fr->light_vp, sizeof s->kept_vp) &&
           (!np || !memcmp(s->kept_parts, fr->part_matrices, (size_t)np * 16 * sizeof(float)));
}

static void keep(fl_pass *p, const fl_frame *fr)
{
    shadow_state *s = p->state;
    int np = fr->parts && fr->part_matrices ? fr->part_count : 0;
    s->kept = 0;
    if (!fr->cpu_displaced || !fr->displaced_gen || np > FL_MAX_PARTS) return;
    s->kept_displaced = fr->displaced_gen;
    memcpy(s->kept_vp, fr->light_vp, sizeof s->kept_vp);
    if (np) memcpy(s->kept_parts, fr->part_matrices, (size_t)np * 16 * sizeof(float));
    s->kept_size = s->size, s->kept_lod = fr->lod, s->kept_nv = fr->vertex_count, s->kept_first = fr->first_index;
    s->kept_count = fr->index_count, s->kept_ranges = fr->ranges, s->kept_part_count = np, s->kept = 1;
}

/* ---- the map drawn on the CPU (llvmpipe) ------------------------------------------------------
 * llvmpipe's draw of the face into the map is ~60 ms of process CPU per live frame at ICT Medium,
 * 1024², and its clear, the parts' draw and the read-back for the C blur ~10 more; fl_raster_depths
 * gives the same depth buffer for the face and the parts (in the GL's draw order) and
 * fl_raster_moments the same moments, bit for bit (test_passes, test_golden compare them), straight
 * into the blur's rows. */
static int cpu_raster = 1, cpu_drawn;
int fl_shadow_set_cpu_raster(int on)
{
    int n = cpu_drawn;
    cpu_raster = on, cpu_drawn = 0;
    return n;
}

/* The parts the GL draws into the map (fl_pass_parts_draw: each not hidden, at its matrix), in its
 * order; -1: one is not known */
static int map_parts(const fl_frame *fr, fl_raster_part *out)
{
    if (!fr->parts || !fr->part_matrices || fr->part_count <= 0) return 0;
    int n = fl_package_part_count(fr->pkg), k = 0;
    for (int i = 0; i < n && i < fr->part_count; i++) {
        fl_part_info info;
        fl_mesh_view m;
        if (i >= FL_MAX_PARTS || fl_package_part_info(fr->pkg, i, &info) || fl_package_part_mesh(fr->pkg, i, &m)) return -1;
        if (info.material == FL_MAT_HIDDEN) continue;
        out[k++] = (fl_raster_part){m.positions, (uint32_t)m.vertex_count, m.indices, (uint32_t)m.index_count, fr->part_matrices + 16 * i};
    }
    return k;
}

/* 1: the face and parts are in s->raster (fl_raster_moments reads them); 0: the GL draws the map */
static fl_status cpu_map(fl_pass *p, fl_frame *fr, int *done)
{
    shadow_state *s = p->state;
    fl_raster_part parts[FL_MAX_PARTS];
    *done = 0;
    if (!cpu_raster || !fl_pass_cpu_blurs() || !fr->cpu_displaced || !fr->displaced_px || !fr->indices || s->size > 16384)
        return FL_OK;   /* (the raster's boxes are 16-bit) */
    int np = map_parts(fr, parts), drawn = 0;
    if (np < 0) return FL_OK;
    fl_status st = fl_raster_depths(&s->raster, fr, fr->light_vp, fr->indices, parts, np, s->size, &drawn);
    size_t rb = fl_raster_bytes(s->raster);
    p->cpu_bytes += rb - s->raster_bytes, s->raster_bytes = rb;
    if (!st && drawn) *done = 1, cpu_drawn++;
    return st;   /* (not drawn: a vertex outside the light's volume, the GL draws it) */
}

/* The GL's draw of the face and the parts into the map (depth-tested, cleared first) */
static fl_status gl_map(fl_pass *p, fl_frame *fr)
{
    shadow_state *s = p->state;
    GLuint prog = 0;
    fl_status st = fl_pass_face_program(fr, s->depth, "vsm depth", "vsm_depth.frag", NULL, &prog);
    if (!st && fr->parts) st = fl_gl_cached(&s->part_depth, "vsm depth (parts)", "parts.vert", "vsm_depth.frag");
    if (!st) st = build_gl_draw(p);
    if (st) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo_draw);
    flgl.Viewport(0, 0, s->size, s->size);
    flgl.ClearColor(1.0f, 1.0f, 0.0f, 0.0f);   /* nothing in the way: depth 1 */
    flgl.ClearDepth(1.0);
    flgl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    s->map_known = 0;
    flgl.Enable(GL_DEPTH_TEST);
    flgl.DepthFunc(GL_LESS);
    st = fl_pass_draw_face(fr, prog, fr->light_vp);
    if (!st && fr->parts) {
        flgl.UseProgram(s->part_depth.id);
        flgl.UniformMatrix4fv(flgl.GetUniformLocation(s->part_depth.id, "u_mvp"), 1, GL_FALSE, fr->light_vp);
        st = fl_pass_parts_draw(fr, s->part_depth.id);
    }
    flgl.Disable(GL_DEPTH_TEST);
    return st;
}

static fl_status shadow_run(fl_pass *p, fl_frame *fr)
{
    shadow_state *s = p->state;
    if (!s->moments || s->size != fr->opt->shadow_size) {
        fl_status st = build(p, fr);
        if (st) return st;
    }
    float up[3];
    fl_pass_up(fr, up);
    fl_shadow_light_matrix(fr->bounds, fr->view->light, up, fr->light_vp);
    fr->shadow_px = NULL;
    if (unchanged(s, fr)) {
        fr->shadow_tex = s->moments, fr->shadow_gen = s->gen;
        fr->shadow_px = s->out;
        memcpy(fr->shadow_box, s->out_box, sizeof fr->shadow_box);
        return FL_OK;
    }
    s->kept = 0, s->out = NULL;
    fr->shadow_gen = s->gen = s->gen + 1 ? s->gen + 1 : 1;   /* (0 = not known) */
    float w[FL_VSM_MAX_RADIUS + 1];
    const int radius = blur_weights(s->size, w);
    /* Lookups land within a texel of the face's footprint (bilinear): the vertical pass blurs that
     * (+ 2 texels), the horizontal one that grown by the vertical radius; the rest keeps the
     * cleared moments (nothing in the way), which no lookup reads. */
    int box[2][4];
    footprint(s, fr, s->size, 2 + radius, box[0]);
    footprint(s, fr, s->size, 2, box[1]);
    box[0][0] = box[1][0], box[0][2] = box[1][2];   /* pass 0 runs along x: only its rows grow */
    int on_cpu = 0;
    fl_status st = cpu_map(p, fr, &on_cpu);
    if (!st && !on_cpu) st = gl_map(p, fr);
    if (!st && fl_pass_cpu_blurs()) {   /* llvmpipe: its 2 passes cost ~40 ms process CPU at 1024² (ICT Medium) */
        st = blur_cpu(p, fr, radius, w, box, on_cpu);
        flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
        if (!st) {
            fr->shadow_tex = s->moments, keep(p, fr);
            fr->shadow_px = s->out;
            memcpy(fr->shadow_box, s->out_box, sizeof fr->shadow_box);
        }
        return st;
    }
    int r_gl = 0;
    if (!st) st = blur_program(s, &r_gl);
    if (!st && !s->fbo_back) st = build_gl_blur(p);
    const GLuint fbo[2] = {s->fbo_tmp, s->fbo_back}, src[2] = {s->moments, s->tmp};
    flgl.Enable(GL_SCISSOR_TEST);
    for (int pass = 0; pass < 2 && !st; pass++) {
        flgl.BindFramebuffer(GL_FRAMEBUFFER, fbo[pass]);
        flgl.Scissor(box[pass][0], box[pass][1], box[pass][2] - box[pass][0] + 1, box[pass][3] - box[pass][1] + 1);
        flgl.UseProgram(s->blur.id);
        fl_pass_bind(s->blur.id, "u_src", 0, src[pass]);
        flgl.Uniform2i(flgl.GetUniformLocation(s->blur.id, "u_dir"), pass == 0, pass == 1);
        st = fl_gl_quad_draw();
    }
    flgl.Disable(GL_SCISSOR_TEST);
    fl_pass_unbind(1);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    if (!st) st = fl_gl_check("shadow pass");
    if (!st) fr->shadow_tex = s->moments, keep(p, fr);
    return st;
}

static fl_status shadow_init(fl_pass *p, fl_frame *fr)
{
    (void)p, (void)fr;   /* targets are made at the first run, at the size then asked for */
    return FL_OK;
}

static void shadow_release(fl_pass *p)
{
    shadow_state *s = p->state;
    release(p);
    free(s->cpu_buf);
    p->cpu_bytes -= s->cpu_room * sizeof(float) + s->raster_bytes;
    fl_raster_free(&s->raster);
    s->raster_bytes = 0;
    s->cpu_buf = NULL, s->cpu_room = 0;
}

const fl_pass_ops fl_pass_shadow = {
    .name = "shadow", .stage = FL_STAGE_SHADOW, .min_quality = 2, .state_size = sizeof(shadow_state),
    .init = shadow_init, .resize = resize, .run = shadow_run, .release = shadow_release,
};
