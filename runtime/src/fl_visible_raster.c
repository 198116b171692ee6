/* fl_visible_raster.c: the composition's visibility buffer (fl_pass_visible.c) drawn on the CPU,
 * for a face the CPU displaced when the GL is llvmpipe. There visible.frag's draw costs ~40 ms at
 * ICT Medium, 512²: 52k triangles of ~1.5 pixels each through a vertex shader, primitive ids,
 * triangle setup and a fragment shader per 4×4 block, mostly on one thread. Here the same
 * ids and depths come from a loop per triangle over its pixels, on the worker threads.
 *
 * The rules are llvmpipe's (Mesa lp_setup_tri.c, lp_rast_tri*.h, lp_state_setup.c), so the
 * pixels are the ones its draw would give: window positions snapped to 1/256 pixel after
 * subtracting the half-pixel centre, half-edge functions in integers with the fill convention
 * of a framebuffer object (a pixel centre on a left edge, or on a horizontal edge running toward
 * +x, is in), the bounding box rounded as it rounds it; depth from the float plane of the
 * window z at the pixel centre, stored as 24-bit unorm (round to nearest), GL_LESS in draw order.
 * A triangle across the viewport's sides is drawn whole, its pixels kept to the viewport (llvmpipe
 * clips it into a fan first: the same pixels but where a clipped vertex's 1/256 snap moves an edge
 * past a pixel centre). Where a vertex is behind the near or beyond the far plane, far outside the
 * viewport or not finite, this declines and the GL draws the buffer as before.
 *
 * Cost (ICT Medium, 512², 47k triangles drawn, boxes of ~4 × 4 pixels): a small triangle's setup
 * (edges at its box's corner in 32 bits, the depth plane) is made once, 16 triangles at a time
 * (AVX-512), into one cache line the bands read; its rows are 16 lanes without branches. */
#include "fl_pass.h"
#include "fl_threads.h"

#ifdef __clang__   /* the float arithmetic as written (it must round as llvmpipe's): clang would fuse a·b + c where the target has FMA */
#pragma STDC FP_CONTRACT OFF
#endif

#include <math.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#ifdef __SSE2__
#include <emmintrin.h>
#endif
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define RASTER_AVX2 1
#endif

typedef struct rvert {
    int32_t x, y;    /* window position − ½, in 1/256 pixel (pixel centres at multiples of 256) */
    float fx, fy, fz;   /* window position (z in [0, 1]) */
} rvert;

enum { BANDS = 16 };   /* rows in bands, each band written by one thread: the same pixels on any thread count */

typedef struct tri_box { int16_t x0, y0, x1, y1; } tri_box;   /* pixels the triangle may cover (y0 > y1: none) */
typedef struct tri_verts { rvert v[3]; uint32_t fast; } tri_verts;   /* its corners, counter-clockwise (.fast = 0: tri_fast's) */
/* A small triangle's setup, made once (not once per band it reaches): its box at most 8 pixels wide
 * and 64 tall, so every edge value in it fits 32 bits. Edge i at pixel (x0 + l, y0 + r) of its box
 * is e[i] − l·sx[i] + r·sy[i] (in: all three > 0); window z there is z0 + dzdx·x + dzdy·y, fused. */
typedef struct tri_fast {
    int32_t e[3], sx[3], sy[3];
    float dzdx, dzdy, z0;
    int16_t x0, y0, x1, y1;   /* its box (as tri_box) */
    uint32_t id, fast;        /* its id; 1: drawn from this (fast8/fast16), 0: by triangle() */
} tri_fast;                   /* (64 bytes: one cache line the bands read per triangle) */
_Static_assert(sizeof(tri_fast) == 64, "tri_fast: one cache line");
/* per triangle drawn: its setup (.f.fast = 1) or its corners for triangle() (.f.fast = 0), in one line */
typedef union tri_slot { tri_fast f; tri_verts t; } tri_slot;
_Static_assert(sizeof(tri_slot) == 64 && offsetof(tri_verts, fast) == offsetof(tri_fast, fast), "tri_slot: one cache line");

typedef struct job {
    const float *pos, *mvp;
    const uint32_t *idx;
    rvert *v;
    uint32_t nv, n;               /* vertices; triangles drawn, in draw order */
    const uint32_t *tri, *id;     /* per triangle drawn: its index in idx / 3, its id */
    tri_box *tb;
    tri_slot *tf;                 /* per triangle drawn */
    const uint32_t *bin, *bin_at;   /* per band b, its triangles in draw order: bin[bin_at[b] .. bin_at[b + 1]) */
    int w, h, rows, shift;          /* rows = 1 << shift per band */
    uint32_t *out_id, *out_depth;   /* pixel (x, y) at [(y − oy)·pitch + x − ox] */
    int ox, oy;
    size_t pitch;
    int box[BANDS][4];
    int clear[4];                   /* the last draw's box: each band clears its rows of it first (x0 > x1: none) */
    atomic_int outside;
    int fast;                       /* small triangles' rows: 16 by fast16(), 8 by fast8() (boxes up to that wide), 0 none (fl_raster_set_scalar) */
} job;

/* a·b + c rounded once, as llvmpipe's fused multiply-add (the double sum rounds the same but
 * for rare double-rounding ties) */
static inline float fused(float a, float b, float c) { return (float)((double)a * (double)b + (double)c); }

/* x rounded to the nearest integer, ties to even (as cvtps2dq), |x| < 2³¹ */
static inline int32_t round_even(float x)
{
    double t = (double)x + 6755399441055744.0;   /* 1.5 · 2⁵²: the sum's last bit is the integer's */
    return (int32_t)(int64_t)(t - 6755399441055744.0);
}

/* as shade.vert and llvmpipe's vertex stage compute them: u_mvp · (p, 1) (sums in column order,
 * no fused multiply-add), 1/w, then x·(1/w)·scale + translate fused */
static void vertices(void *ctx, int b, int e)
{
    job *j = ctx;
    const float *m = j->mvp;
    float sx = 0.5f * (float)j->w, sy = 0.5f * (float)j->h;
    int outside = 0;
    for (int i = b; i < e; i++) {
        const float *p = j->pos + 3 * (size_t)i;
        float c[4];
        for (int k = 0; k < 4; k++) c[k] = m[k] * p[0] + m[4 + k] * p[1] + m[8 + k] * p[2] + m[12 + k];
        if (!(c[3] > 0.0f) || !(fabsf(c[2]) <= c[3])) {   /* llvmpipe would clip at the near or far plane */
            outside = 1;
            continue;
        }
        float iw = 1.0f / c[3];
        rvert *o = &j->v[i];
        o->fx = fused(c[0] * iw, sx, sx), o->fy = fused(c[1] * iw, sy, sy), o->fz = fused(c[2] * iw, 0.5f, 0.5f);
        if (!(fabsf(o->fx) < 65536.0f) || !(fabsf(o->fy) < 65536.0f)) {   /* keeps the edge functions in 64 bits */
            outside = 1;
            continue;
        }
        o->x = round_even((o->fx - 0.5f) * 256.0f), o->y = round_even((o->fy - 0.5f) * 256.0f);
    }
    if (outside) atomic_store(&j->outside, 1);
}

#ifdef RASTER_AVX2
/* a·b + c in double, rounded to float once: fused() 8 lanes at a time */
__attribute__((target("avx512f"), always_inline)) static inline __m512 fused16(__m512 a, __m512d b, __m512d c)
{
    __m256 lo = _mm512_cvtpd_ps(_mm512_add_pd(_mm512_mul_pd(_mm512_cvtps_pd(_mm512_castps512_ps256(a)), b), c));
    __m256 hi = _mm512_cvtpd_ps(_mm512_add_pd(_mm512_mul_pd(_mm512_cvtps_pd(_mm256_castpd_ps(_mm512_extractf64x4_pd(_mm512_castps_pd(a), 1))), b), c));
    return _mm512_castpd_ps(_mm512_insertf64x4(_mm512_castps_pd(_mm512_castps256_ps512(lo)), _mm256_castps_pd(hi), 1));
}

/* vertices() 16 at a time (AVX-512F): the same operations in the same order */
__attribute__((target("avx512f"))) static void vertices16(void *ctx, int b, int e)
{
    job *j = ctx;
    const float *m = j->mvp;
    float sx = 0.5f * (float)j->w, sy = 0.5f * (float)j->h;
    const __m512i three = _mm512_mullo_epi32(_mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15), _mm512_set1_epi32(3));
    const __m512i five = _mm512_mullo_epi32(_mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15), _mm512_set1_epi32(5));
    const __m512d dsx = _mm512_set1_pd(sx), dsy = _mm512_set1_pd(sy), dhalf = _mm512_set1_pd(0.5);
    const __m512 zero = _mm512_setzero_ps(), lim = _mm512_set1_ps(65536.0f), half = _mm512_set1_ps(0.5f), sub = _mm512_set1_ps(256.0f);
    __mmask16 bad = 0;
    int i = b;
    for (; i + 16 <= e; i += 16) {
        const float *p = j->pos + 3 * (size_t)i;
        __m512 px = _mm512_i32gather_ps(three, p, 4), py = _mm512_i32gather_ps(three, p + 1, 4), pz = _mm512_i32gather_ps(three, p + 2, 4);
        __m512 c[4];
        for (int k = 0; k < 4; k++)
            c[k] = _mm512_add_ps(_mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(_mm512_set1_ps(m[k]), px), _mm512_mul_ps(_mm512_set1_ps(m[4 + k]), py)),
                                               _mm512_mul_ps(_mm512_set1_ps(m[8 + k]), pz)),
                                 _mm512_set1_ps(m[12 + k]));
        __mmask16 ok = _mm512_cmp_ps_mask(c[3], zero, _CMP_GT_OQ) & _mm512_cmp_ps_mask(_mm512_abs_ps(c[2]), c[3], _CMP_LE_OQ);
        __m512 iw = _mm512_div_ps(_mm512_set1_ps(1.0f), c[3]);
        __m512 fx = fused16(_mm512_mul_ps(c[0], iw), dsx, dsx), fy = fused16(_mm512_mul_ps(c[1], iw), dsy, dsy);
        __m512 fz = fused16(_mm512_mul_ps(c[2], iw), dhalf, dhalf);
        ok &= _mm512_cmp_ps_mask(_mm512_abs_ps(fx), lim, _CMP_LT_OQ) & _mm512_cmp_ps_mask(_mm512_abs_ps(fy), lim, _CMP_LT_OQ);
        bad |= (__mmask16)~ok;
        __m512i x = _mm512_cvtps_epi32(_mm512_mul_ps(_mm512_sub_ps(fx, half), sub)), y = _mm512_cvtps_epi32(_mm512_mul_ps(_mm512_sub_ps(fy, half), sub));
        int *o = (int *)(j->v + i);   /* (rvert: x, y, fx, fy, fz) */
        _mm512_i32scatter_epi32(o, five, x, 4), _mm512_i32scatter_epi32(o + 1, five, y, 4);
        _mm512_i32scatter_ps(o + 2, five, fx, 4), _mm512_i32scatter_ps(o + 3, five, fy, 4), _mm512_i32scatter_ps(o + 4, five, fz, 4);
    }
    if (bad) atomic_store(&j->outside, 1);
    if (i < e) vertices(ctx, i, e);
}
#endif

/* box (x0, y0, x1, y1, inclusive; x0 > x1: empty) grown to hold [x0, x1] × [y0, y1] */
static inline void grow_box(int box[4], int x0, int y0, int x1, int y1)
{
    if (x0 < box[0]) box[0] = x0;
    if (y0 < box[1]) box[1] = y0;
    if (x1 > box[2]) box[2] = x1;
    if (y1 > box[3]) box[3] = y1;
}

static inline int32_t min3(int32_t a, int32_t b, int32_t c) { return a < b ? (a < c ? a : c) : (b < c ? b : c); }
static inline int32_t max3(int32_t a, int32_t b, int32_t c) { return a > b ? (a > c ? a : c) : (b > c ? b : c); }

/* triangle k's vertices, turned counter-clockwise as llvmpipe turns them (v1, v0, v2); 0 = no area */
static int corners(const job *j, uint32_t k, const rvert *v[3])
{
    const uint32_t *i = j->idx + 3 * (size_t)j->tri[k];
    const rvert *a = &j->v[i[0]], *b = &j->v[i[1]], *c = &j->v[i[2]];
    int64_t area = (int64_t)(a->x - b->x) * (c->y - a->y) - (int64_t)(c->x - a->x) * (a->y - b->y);
    if (area < 0) { const rvert *t = a; a = b, b = t; }
    v[0] = a, v[1] = b, v[2] = c;
    return area != 0;
}

/* Bits n of a row, from its first pixel on: all three edge values (e at the first, falling by s
 * per pixel) > 0. 32-bit: the caller keeps the triangle within 64 pixels. */
static inline uint64_t row_mask(const int32_t e[3], const int32_t s[3], int n)
{
    uint64_t m = 0;
#ifdef __SSE2__
    __m128i E[3], S[3], zero = _mm_setzero_si128();
    for (int i = 0; i < 3; i++)
        E[i] = _mm_sub_epi32(_mm_set1_epi32(e[i]), _mm_setr_epi32(0, s[i], 2 * s[i], 3 * s[i])), S[i] = _mm_set1_epi32(4 * s[i]);
    for (int g = 0; g < n; g += 4) {
        __m128i in = _mm_and_si128(_mm_and_si128(_mm_cmpgt_epi32(E[0], zero), _mm_cmpgt_epi32(E[1], zero)), _mm_cmpgt_epi32(E[2], zero));
        m |= (uint64_t)(unsigned)_mm_movemask_ps(_mm_castsi128_ps(in)) << g;
        for (int i = 0; i < 3; i++) E[i] = _mm_sub_epi32(E[i], S[i]);
    }
#else
    for (int x = 0; x < n; x++)
        if (e[0] - s[0] * x > 0 && e[1] - s[1] * x > 0 && e[2] - s[2] * x > 0) m |= 1ull << x;
#endif
    return n < 64 ? m & ((1ull << n) - 1) : m;
}

/* a triangle's setup: its half-edge functions and depth plane */
typedef struct tri_setup {
    int64_t cc[3], dx[3], dy[3];   /* a pixel (x, y) is in where every cc + dy·y·256 − dx·x·256 > 0 */
    float dzdx, dzdy, z0;          /* window z at the pixel centre (x, y): z0 + dzdx·x + dzdy·y, fused as llvmpipe */
    int small;                     /* within 64 pixels each way: every edge value in the box fits 32 bits */
} tri_setup;

__attribute__((always_inline)) static inline void setup(const rvert *const v[3], tri_setup *q)
{
    for (int i = 0; i < 3; i++) {   /* half-edge functions (lp_setup_tri.c): a pixel is in where all are > 0 */
        const rvert *p = v[i], *n = v[(i + 1) % 3];
        q->dx[i] = p->y - n->y, q->dy[i] = p->x - n->x;   /* its dcdx, dcdy */
        q->cc[i] = q->dx[i] * p->x - q->dy[i] * p->y;
        if (q->dx[i] < 0 || (q->dx[i] == 0 && q->dy[i] > 0)) q->cc[i]++;   /* the fill convention of a framebuffer object */
    }
    /* depth: lp_state_setup.c's plane of z over the float positions, a0 at the pixel-centre origin */
    const rvert *a = v[0], *b = v[1], *c = v[2];
    float fdx01 = a->fx - b->fx, fdy01 = a->fy - b->fy, fdx20 = c->fx - a->fx, fdy20 = c->fy - a->fy;
    float ooa = 1.0f / (fdx01 * fdy20 - fdy01 * fdx20);
    float dz01 = a->fz - b->fz, dz20 = c->fz - a->fz;
    q->dzdx = dz01 * (fdy20 * ooa) - dz20 * (fdy01 * ooa), q->dzdy = (fdx01 * ooa) * dz20 - (fdx20 * ooa) * dz01;
    q->z0 = a->fz - (q->dzdx * (a->fx - 0.5f) + q->dzdy * (a->fy - 0.5f));
    /* (|dcdx| ≤ 2¹⁴, offsets ≤ 2¹⁴ + 256) */
    q->small = max3(a->x, b->x, c->x) - min3(a->x, b->x, c->x) < 64 * 256 && max3(a->y, b->y, c->y) - min3(a->y, b->y, c->y) < 64 * 256;
}

/* each drawn triangle's pixel box, llvmpipe's rounding (x0 = ⌊min⌋, x1 = ⌊(max − 1)⌋ in 1/256), kept to the
 * viewport; a small one's setup (fast8) or else its corners (triangle) */
static void box_one(job *j, int k)
{
    {
        const rvert *v[3];
        tri_box *t = &j->tb[k];
        t->y0 = 1, t->y1 = 0;
        if (!corners(j, (uint32_t)k, v)) return;
        int x0 = min3(v[0]->x, v[1]->x, v[2]->x) >> 8, x1 = (max3(v[0]->x, v[1]->x, v[2]->x) - 1) >> 8;
        int y0 = min3(v[0]->y, v[1]->y, v[2]->y) >> 8, y1 = (max3(v[0]->y, v[1]->y, v[2]->y) - 1) >> 8;
        if (x0 < 0) x0 = 0;
        if (y0 < 0) y0 = 0;
        if (x1 > j->w - 1) x1 = j->w - 1;
        if (y1 > j->h - 1) y1 = j->h - 1;
        if (x0 > x1 || y0 > y1) return;
        t->x0 = (int16_t)x0, t->x1 = (int16_t)x1, t->y0 = (int16_t)y0, t->y1 = (int16_t)y1;
        j->tf[k].f.fast = 0;
        if (x1 - x0 < j->fast) {
            tri_setup q;
            setup(v, &q);
            if (q.small) {
                tri_fast *f = &j->tf[k].f;
                int64_t X = (int64_t)x0 << 8, Y = (int64_t)y0 << 8;
                for (int i = 0; i < 3; i++)
                    f->e[i] = (int32_t)(q.cc[i] + q.dy[i] * Y - q.dx[i] * X), f->sx[i] = (int32_t)(q.dx[i] * 256), f->sy[i] = (int32_t)(q.dy[i] * 256);
                f->dzdx = q.dzdx, f->dzdy = q.dzdy, f->z0 = q.z0;
                f->x0 = t->x0, f->y0 = t->y0, f->x1 = t->x1, f->y1 = t->y1, f->id = j->id[k], f->fast = 1;
                return;
            }
        }
        for (int i = 0; i < 3; i++) j->tf[k].t.v[i] = *v[i];
    }
}

#ifdef RASTER_AVX2
/* box_one() for 16 triangles at a time (AVX-512F), where each is small: every product below then
 * fits 32 bits (spans < 2¹⁴, offsets in the box < 2¹⁴ + 256), and the depth plane is setup()'s float
 * arithmetic in the same order. The rest (large, or wider than 16 pixels) go through box_one(). */
__attribute__((target("avx512f"))) static void boxes16(job *j, int b, int e)
{
    const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    const int *vb = (const int *)j->v;
    const __m512i lim = _mm512_set1_epi32(64 * 256), zero = _mm512_setzero_si512(), one = _mm512_set1_epi32(1);
    const __m512i wmax = _mm512_set1_epi32(j->w - 1), hmax = _mm512_set1_epi32(j->h - 1), fifteen = _mm512_set1_epi32(15);
    const __m512 half = _mm512_set1_ps(0.5f), fone = _mm512_set1_ps(1.0f);
    int k = b;
    for (; k + 16 <= e; k += 16) {
        __m512i t3 = _mm512_mullo_epi32(_mm512_loadu_si512(j->tri + k), _mm512_set1_epi32(3));
        __m512i vi[3], X[3], Y[3];
        __m512 FX[3], FY[3], FZ[3];
        for (int i = 0; i < 3; i++) {
            vi[i] = _mm512_mullo_epi32(_mm512_i32gather_epi32(_mm512_add_epi32(t3, _mm512_set1_epi32(i)), (const int *)j->idx, 4), _mm512_set1_epi32(5));
            X[i] = _mm512_i32gather_epi32(vi[i], vb, 4), Y[i] = _mm512_i32gather_epi32(vi[i], vb + 1, 4);
            FX[i] = _mm512_i32gather_ps(vi[i], (const float *)(vb + 2), 4), FY[i] = _mm512_i32gather_ps(vi[i], (const float *)(vb + 3), 4);
            FZ[i] = _mm512_i32gather_ps(vi[i], (const float *)(vb + 4), 4);
        }
        __m512i xmin = _mm512_min_epi32(_mm512_min_epi32(X[0], X[1]), X[2]), xmax = _mm512_max_epi32(_mm512_max_epi32(X[0], X[1]), X[2]);
        __m512i ymin = _mm512_min_epi32(_mm512_min_epi32(Y[0], Y[1]), Y[2]), ymax = _mm512_max_epi32(_mm512_max_epi32(Y[0], Y[1]), Y[2]);
        __mmask16 small = _mm512_cmplt_epi32_mask(_mm512_sub_epi32(xmax, xmin), lim) & _mm512_cmplt_epi32_mask(_mm512_sub_epi32(ymax, ymin), lim);
        /* corners(): area of (a, b, c), a and b swapped where it is negative */
        __m512i area = _mm512_sub_epi32(_mm512_mullo_epi32(_mm512_sub_epi32(X[0], X[1]), _mm512_sub_epi32(Y[2], Y[0])),
                                        _mm512_mullo_epi32(_mm512_sub_epi32(X[2], X[0]), _mm512_sub_epi32(Y[0], Y[1])));
        __mmask16 neg = _mm512_cmplt_epi32_mask(area, zero), flat = _mm512_cmpeq_epi32_mask(area, zero);
        {
            __m512i tx = X[0], ty = Y[0];
            __m512 tfx = FX[0], tfy = FY[0], tfz = FZ[0];
            X[0] = _mm512_mask_blend_epi32(neg, X[0], X[1]), X[1] = _mm512_mask_blend_epi32(neg, X[1], tx);
            Y[0] = _mm512_mask_blend_epi32(neg, Y[0], Y[1]), Y[1] = _mm512_mask_blend_epi32(neg, Y[1], ty);
            FX[0] = _mm512_mask_blend_ps(neg, FX[0], FX[1]), FX[1] = _mm512_mask_blend_ps(neg, FX[1], tfx);
            FY[0] = _mm512_mask_blend_ps(neg, FY[0], FY[1]), FY[1] = _mm512_mask_blend_ps(neg, FY[1], tfy);
            FZ[0] = _mm512_mask_blend_ps(neg, FZ[0], FZ[1]), FZ[1] = _mm512_mask_blend_ps(neg, FZ[1], tfz);
        }
        /* the box, kept to the viewport */
        __m512i x0 = _mm512_max_epi32(_mm512_srai_epi32(xmin, 8), zero), x1 = _mm512_min_epi32(_mm512_srai_epi32(_mm512_sub_epi32(xmax, one), 8), wmax);
        __m512i y0 = _mm512_max_epi32(_mm512_srai_epi32(ymin, 8), zero), y1 = _mm512_min_epi32(_mm512_srai_epi32(_mm512_sub_epi32(ymax, one), 8), hmax);
        __mmask16 empty = flat | _mm512_cmpgt_epi32_mask(x0, x1) | _mm512_cmpgt_epi32_mask(y0, y1);
        __mmask16 fast = small & ~empty & _mm512_cmple_epi32_mask(_mm512_sub_epi32(x1, x0), fifteen);
        /* edges at the box's corner (setup()'s, less the box's origin) */
        __m512i X0 = _mm512_slli_epi32(x0, 8), Y0 = _mm512_slli_epi32(y0, 8);
        int32_t ev[9][16] __attribute__((aligned(64)));
        float zv[3][16] __attribute__((aligned(64)));
        int32_t bv[4][16] __attribute__((aligned(64)));
        for (int i = 0; i < 3; i++) {
            int n = i == 2 ? 0 : i + 1;
            __m512i dx = _mm512_sub_epi32(Y[i], Y[n]), dy = _mm512_sub_epi32(X[i], X[n]);
            __m512i c = _mm512_sub_epi32(_mm512_mullo_epi32(dx, _mm512_sub_epi32(X[i], X0)), _mm512_mullo_epi32(dy, _mm512_sub_epi32(Y[i], Y0)));
            __mmask16 fill = _mm512_cmplt_epi32_mask(dx, zero) | (_mm512_cmpeq_epi32_mask(dx, zero) & _mm512_cmpgt_epi32_mask(dy, zero));
            _mm512_store_si512(ev[i], _mm512_mask_add_epi32(c, fill, c, one));
            _mm512_store_si512(ev[3 + i], _mm512_slli_epi32(dx, 8));
            _mm512_store_si512(ev[6 + i], _mm512_slli_epi32(dy, 8));
        }
        /* depth plane (lp_state_setup.c, as setup()) */
        __m512 fdx01 = _mm512_sub_ps(FX[0], FX[1]), fdy01 = _mm512_sub_ps(FY[0], FY[1]);
        __m512 fdx20 = _mm512_sub_ps(FX[2], FX[0]), fdy20 = _mm512_sub_ps(FY[2], FY[0]);
        __m512 ooa = _mm512_div_ps(fone, _mm512_sub_ps(_mm512_mul_ps(fdx01, fdy20), _mm512_mul_ps(fdy01, fdx20)));
        __m512 dz01 = _mm512_sub_ps(FZ[0], FZ[1]), dz20 = _mm512_sub_ps(FZ[2], FZ[0]);
        __m512 dzdx = _mm512_sub_ps(_mm512_mul_ps(dz01, _mm512_mul_ps(fdy20, ooa)), _mm512_mul_ps(dz20, _mm512_mul_ps(fdy01, ooa)));
        __m512 dzdy = _mm512_sub_ps(_mm512_mul_ps(_mm512_mul_ps(fdx01, ooa), dz20), _mm512_mul_ps(_mm512_mul_ps(fdx20, ooa), dz01));
        __m512 z0 = _mm512_sub_ps(FZ[0], _mm512_add_ps(_mm512_mul_ps(dzdx, _mm512_sub_ps(FX[0], half)), _mm512_mul_ps(dzdy, _mm512_sub_ps(FY[0], half))));
        _mm512_store_ps(zv[0], dzdx), _mm512_store_ps(zv[1], dzdy), _mm512_store_ps(zv[2], z0);
        _mm512_store_si512(bv[0], x0), _mm512_store_si512(bv[1], y0), _mm512_store_si512(bv[2], x1), _mm512_store_si512(bv[3], y1);
        for (int l = 0; l < 16; l++) {
            int q = k + l;
            if (!(fast >> l & 1)) {
                box_one(j, q);
                continue;
            }
            tri_box *t = &j->tb[q];
            t->x0 = (int16_t)bv[0][l], t->y0 = (int16_t)bv[1][l], t->x1 = (int16_t)bv[2][l], t->y1 = (int16_t)bv[3][l];
            tri_fast *f = &j->tf[q].f;
            for (int i = 0; i < 3; i++) f->e[i] = ev[i][l], f->sx[i] = ev[3 + i][l], f->sy[i] = ev[6 + i][l];
            f->dzdx = zv[0][l], f->dzdy = zv[1][l], f->z0 = zv[2][l];
            f->x0 = t->x0, f->y0 = t->y0, f->x1 = t->x1, f->y1 = t->y1, f->id = j->id[q], f->fast = 1;
        }
        (void)lane;
    }
    for (; k < e; k++) box_one(j, k);
}
#endif

static void boxes(void *ctx, int b, int e)
{
    job *j = ctx;
#ifdef RASTER_AVX2
    if (j->fast == 16) {
        boxes16(j, b, e);
        return;
    }
#endif
    for (int k = b; k < e; k++) box_one(j, k);
}

/* drawn triangle k over its box's rows [r0, r1] */
static void triangle(job *j, uint32_t k, int r0, int r1, int box[4])
{
    const rvert *v[3] = {&j->tf[k].t.v[0], &j->tf[k].t.v[1], &j->tf[k].t.v[2]};
    const tri_box *t = &j->tb[k];
    int x0 = t->x0, x1 = t->x1;
    tri_setup q;
    setup(v, &q);
    const int64_t *cc = q.cc, *dx = q.dx, *dy = q.dy;
    float dzdx = q.dzdx, dzdy = q.dzdy, z0 = q.z0;
    int small = q.small;
    int32_t s32[3] = {(int32_t)(dx[0] * 256), (int32_t)(dx[1] * 256), (int32_t)(dx[2] * 256)};
    uint32_t id = j->id[k];
    for (int y = r0; y <= r1; y++) {
        int64_t Y = (int64_t)y << 8;
        uint32_t *id_row = j->out_id + (size_t)(y - j->oy) * j->pitch, *z_row = j->out_depth + (size_t)(y - j->oy) * j->pitch;
        for (int xs = x0; xs <= x1; xs += 64) {   /* 64 pixels at a time */
            int n = x1 - xs + 1 < 64 ? x1 - xs + 1 : 64;
            int64_t X = (int64_t)xs << 8, e[3] = {cc[0] + dy[0] * Y - dx[0] * X, cc[1] + dy[1] * Y - dx[1] * X, cc[2] + dy[2] * Y - dx[2] * X};
            uint64_t m = 0;
            if (small) {
                int32_t e32[3] = {(int32_t)e[0], (int32_t)e[1], (int32_t)e[2]};
                m = row_mask(e32, s32, n);
            } else {
                for (int x = 0; x < n; x++)
                    if (e[0] - dx[0] * 256 * x > 0 && e[1] - dx[1] * 256 * x > 0 && e[2] - dx[2] * 256 * x > 0) m |= 1ull << x;
            }
            for (; m; m &= m - 1) {
                int x = xs + __builtin_ctzll(m);
                float z = fused(dzdy, (float)y, fused(dzdx, (float)x, z0));
                z = z > 0.0f ? (z < 1.0f ? z : 1.0f) : 0.0f;
                uint32_t d = (uint32_t)round_even(z * 16777215.0f);
                d = d << 8 | d >> 16;   /* as GL_UNSIGNED_INT (d / (2²⁴ − 1) = that / (2³² − 1) whichever way Mesa converts) */
                if (d >= z_row[x - j->ox]) continue;
                z_row[x - j->ox] = d, id_row[x - j->ox] = id;
                grow_box(box, x, y, x, y);
            }
        }
    }
}

#ifdef RASTER_AVX2
/* triangle() for a small triangle (boxes() made its setup: .fast = 1), a row of 8 lanes at a time
 * (AVX2; FMA is what llvmpipe's depth interpolation compiles to, so the depths are the same) */
__attribute__((target("avx2,fma"))) static void fast8(job *j, uint32_t k, int r0, int r1, int box[4])
{
    const tri_fast *f = &j->tf[k].f;
    int x0 = f->x0, n = f->x1 - f->x0 + 1, dr = r0 - f->y0;
    const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7), zero = _mm256_setzero_si256();
    const __m256i valid = _mm256_cmpgt_epi32(_mm256_set1_epi32(n), lane), sign = _mm256_set1_epi32((int)0x80000000u);
    __m256i E[3], S[3];
    for (int i = 0; i < 3; i++)
        E[i] = _mm256_sub_epi32(_mm256_set1_epi32(f->e[i] + dr * f->sy[i]), _mm256_mullo_epi32(lane, _mm256_set1_epi32(f->sx[i]))),
        S[i] = _mm256_set1_epi32(f->sy[i]);
    const __m256 zx = _mm256_fmadd_ps(_mm256_set1_ps(f->dzdx), _mm256_cvtepi32_ps(_mm256_add_epi32(lane, _mm256_set1_epi32(x0))),
                                      _mm256_set1_ps(f->z0));
    const __m256 dzdy = _mm256_set1_ps(f->dzdy), one = _mm256_set1_ps(1.0f), unorm = _mm256_set1_ps(16777215.0f);
    const __m256i id = _mm256_set1_epi32((int)f->id);
    unsigned cols = 0;   /* the columns and rows this triangle won, for the box */
    int wy0 = 1 << 30, wy1 = -1;
    size_t w = j->pitch, at = (size_t)(r0 - j->oy) * w + (size_t)(x0 - j->ox);
    int *z_row = (int *)(j->out_depth + at), *id_row = (int *)(j->out_id + at);
    for (int y = r0; y <= r1; y++, z_row += w, id_row += w) {
        __m256i in = _mm256_and_si256(_mm256_and_si256(_mm256_cmpgt_epi32(E[0], zero), _mm256_cmpgt_epi32(E[1], zero)),
                                      _mm256_and_si256(_mm256_cmpgt_epi32(E[2], zero), valid));
        for (int i = 0; i < 3; i++) E[i] = _mm256_add_epi32(E[i], S[i]);
        if (_mm256_testz_si256(in, in)) continue;
        __m256 z = _mm256_fmadd_ps(dzdy, _mm256_set1_ps((float)y), zx);
        z = _mm256_min_ps(_mm256_max_ps(z, _mm256_setzero_ps()), one);   /* (NaN → 0, as triangle()'s clamp) */
        __m256i d = _mm256_cvtps_epi32(_mm256_mul_ps(z, unorm));         /* round to nearest even */
        d = _mm256_or_si256(_mm256_slli_epi32(d, 8), _mm256_srli_epi32(d, 16));
        __m256i cur = _mm256_maskload_epi32(z_row, in);   /* (lanes off the box are not read) */
        __m256i win = _mm256_and_si256(in, _mm256_cmpgt_epi32(_mm256_xor_si256(cur, sign), _mm256_xor_si256(d, sign)));
        unsigned bits = (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(win));
        if (!bits) continue;
        _mm256_maskstore_epi32(z_row, win, d);
        _mm256_maskstore_epi32(id_row, win, id);
        cols |= bits, wy1 = y;
        if (wy0 > y) wy0 = y;
    }
    if (cols) grow_box(box, x0 + __builtin_ctz(cols), wy0, x0 + 31 - __builtin_clz(cols), wy1);
}

/* fast8() 16 lanes wide (AVX-512F), boxes up to 16 pixels wide; without branches in the rows (a
 * masked load or store of no lanes does nothing), which mispredicted on ~1.5-pixel triangles */
__attribute__((target("avx512f,fma"))) static void fast16(job *j, uint32_t k, int r0, int r1, int box[4])
{
    const tri_fast *f = &j->tf[k].f;
    int x0 = f->x0, n = f->x1 - f->x0 + 1, dr = r0 - f->y0;
    const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15), zero = _mm512_setzero_si512();
    const __mmask16 valid = (__mmask16)((1u << n) - 1u);
    __m512i E0 = _mm512_sub_epi32(_mm512_set1_epi32(f->e[0] + dr * f->sy[0]), _mm512_mullo_epi32(lane, _mm512_set1_epi32(f->sx[0])));
    __m512i E1 = _mm512_sub_epi32(_mm512_set1_epi32(f->e[1] + dr * f->sy[1]), _mm512_mullo_epi32(lane, _mm512_set1_epi32(f->sx[1])));
    __m512i E2 = _mm512_sub_epi32(_mm512_set1_epi32(f->e[2] + dr * f->sy[2]), _mm512_mullo_epi32(lane, _mm512_set1_epi32(f->sx[2])));
    const __m512i S0 = _mm512_set1_epi32(f->sy[0]), S1 = _mm512_set1_epi32(f->sy[1]), S2 = _mm512_set1_epi32(f->sy[2]);
    const __m512 zx = _mm512_fmadd_ps(_mm512_set1_ps(f->dzdx), _mm512_cvtepi32_ps(_mm512_add_epi32(lane, _mm512_set1_epi32(x0))),
                                      _mm512_set1_ps(f->z0));
    const __m512 dzdy = _mm512_set1_ps(f->dzdy), one = _mm512_set1_ps(1.0f), unorm = _mm512_set1_ps(16777215.0f);
    const __m512i id = _mm512_set1_epi32((int)f->id);
    unsigned cols = 0;   /* the columns and rows this triangle won, for the box */
    int wy0 = 1 << 30, wy1 = -1;
    size_t w = j->pitch, at = (size_t)(r0 - j->oy) * w + (size_t)(x0 - j->ox);
    int *z_row = (int *)(j->out_depth + at), *id_row = (int *)(j->out_id + at);
    for (int y = r0; y <= r1; y++, z_row += w, id_row += w) {
        __mmask16 in = _mm512_mask_cmpgt_epi32_mask(_mm512_mask_cmpgt_epi32_mask(_mm512_mask_cmpgt_epi32_mask(valid, E0, zero), E1, zero),
                                                    E2, zero);
        E0 = _mm512_add_epi32(E0, S0), E1 = _mm512_add_epi32(E1, S1), E2 = _mm512_add_epi32(E2, S2);
        __m512 z = _mm512_fmadd_ps(dzdy, _mm512_set1_ps((float)y), zx);
        z = _mm512_min_ps(_mm512_max_ps(z, _mm512_setzero_ps()), one);   /* (NaN → 0, as triangle()'s clamp) */
        __m512i d = _mm512_cvtps_epi32(_mm512_mul_ps(z, unorm));         /* round to nearest even */
        d = _mm512_or_si512(_mm512_slli_epi32(d, 8), _mm512_srli_epi32(d, 16));
        __m512i cur = _mm512_maskz_loadu_epi32(in, z_row);   /* (lanes off the box are not read) */
        __mmask16 win = _mm512_mask_cmpgt_epu32_mask(in, cur, d);
        _mm512_mask_storeu_epi32(z_row, win, d);
        _mm512_mask_storeu_epi32(id_row, win, id);
        unsigned wb = (unsigned)win;
        cols |= wb;
        wy0 = wb && wy0 > y ? y : wy0, wy1 = wb ? y : wy1;
    }
    if (cols) grow_box(box, x0 + __builtin_ctz(cols), wy0, x0 + 31 - __builtin_clz(cols), wy1);
}
#endif

static void band(void *ctx, int b, int e)
{
    job *j = ctx;
    for (int k = b; k < e; k++) {
        int r0 = k * j->rows, r1 = r0 + j->rows - 1 < j->h - 1 ? r0 + j->rows - 1 : j->h - 1;
        int *box = j->box[k];
        box[0] = box[1] = 1 << 30, box[2] = box[3] = -1;
        for (int y = r0 > j->clear[1] ? r0 : j->clear[1]; j->clear[0] <= j->clear[2] && y <= r1 && y <= j->clear[3]; y++) {
            size_t o = (size_t)(y - j->oy) * j->pitch + (size_t)(j->clear[0] - j->ox), n = (size_t)(j->clear[2] - j->clear[0] + 1) * 4;
            memset(j->out_id + o, 0, n), memset(j->out_depth + o, 0xff, n);   /* (0xffffffff: nothing drawn) */
        }
        for (uint32_t i = j->bin_at[k], e1 = j->bin_at[k + 1]; i < e1; i++) {
            uint32_t t = j->bin[i];
            if (i + 8 < e1) __builtin_prefetch(&j->tf[j->bin[i + 8]]);
#ifdef RASTER_AVX2
            const tri_fast *f = &j->tf[t].f;
            if (f->fast) {
                int y0 = f->y0 > r0 ? f->y0 : r0, y1 = f->y1 < r1 ? f->y1 : r1;
                if (j->fast == 16) fast16(j, t, y0, y1, box);
                else fast8(j, t, y0, y1, box);
                continue;
            }
#endif
            const tri_box *q = &j->tb[t];
            triangle(j, t, q->y0 > r0 ? q->y0 : r0, q->y1 < r1 ? q->y1 : r1, box);
        }
    }
}

static int raster_scalar;
int fl_raster_set_scalar(int on)
{
    int was = raster_scalar;
    raster_scalar = on;
    return was;
}

/* The per-triangle arrays a draw works in: nothing in them is read after it but the light view's
 * setups, by fl_raster_moments right after. A raster's own, or one a face's rasters share (fr->raster_scratch). */
struct fl_raster_scratch {
    uint32_t *tri, *tid, nt;  /* the triangles drawn and their ids (room for nt) */
    tri_box *tb;
    tri_slot *tf;
    uint32_t *bin, nbin;   /* the bands' triangle lists (room for nbin) */
};

fl_raster_scratch *fl_raster_scratch_new(void) { return calloc(1, sizeof(fl_raster_scratch)); }

static void scratch_clear(fl_raster_scratch *sc) { free(sc->tri), free(sc->tb), free(sc->tf), free(sc->bin), memset(sc, 0, sizeof *sc); }

void fl_raster_scratch_free(fl_raster_scratch **sp)
{
    if (*sp) scratch_clear(*sp), free(*sp);
    *sp = NULL;
}

size_t fl_raster_scratch_bytes(const fl_raster_scratch *sc)
{
    return sc ? (size_t)sc->nt * (2 * sizeof(uint32_t) + sizeof(tri_box) + sizeof(tri_slot)) + (size_t)sc->nbin * 4 : 0;
}

struct fl_raster {
    int w, h;
    uint32_t *id, *depth;   /* w × h, row 0 at the bottom (as the GL's); depth: 24-bit unorm << 8; windowed: pw × ph from (ox, oy) */
    int windowed;           /* 1: id/depth hold only the last draw's window, the triangles' boxes (the light view: ~¼ of 1024²) */
    int ox, oy, pw, ph;     /* that window (pw = w, ph = h, at 0, 0 where not windowed) */
    size_t room;            /* pixels id and depth have room for */
    int box[4];             /* what the last draw covered (x0 > x1: nothing) */
    rvert *v;
    uint32_t nv;
    fl_raster_scratch own;          /* (where the frame has no shared one) */
    const fl_raster_scratch *used;  /* the last draw's */
    const uint32_t *idx;     /* the last draw's indices (the ids' triangles) */
    int ident;               /* 1: it drew triangle t of idx as its t-th (tf[t] is triangle t's) */
    float *lpos;             /* the light view's vertices: the face's, then each part's placed by its matrix */
    uint32_t *lidx, lpos_room, lidx_room;   /* its triangles: the face's index range, then the parts' (room in floats / indices) */
    /* what the last draw was drawn from: the same again (a held expression, the same view) is the same buffer */
    int last_ok;
    float *last_pos, last_mvp[16];
    const uint32_t *last_idx;
    uint32_t last_nv, last_n;
    int last_scalar;
};

void fl_raster_free(fl_raster **rp)
{
    fl_raster *r = *rp;
    if (!r) return;
    free(r->id), free(r->depth), free(r->v), scratch_clear(&r->own), free(r->last_pos), free(r->lpos), free(r->lidx), free(r);
    *rp = NULL;
}

static void clear_box(fl_raster *r, const int b[4])
{
    for (int y = b[1]; y <= b[3]; y++) {
        size_t o = (size_t)y * (size_t)r->w + (size_t)b[0];
        memset(r->id + o, 0, (size_t)(b[2] - b[0] + 1) * 4);
        memset(r->depth + o, 0xff, (size_t)(b[2] - b[0] + 1) * 4);   /* 0xffffffff: nothing drawn */
    }
}

/* What a draw rasters: the triangles of idx in [first, first + count), or (ranges) the ranges'
 * not hidden, one id slot each (the composition's), over nv vertices at pos. */
typedef struct geom {
    const float *pos;
    uint32_t nv;
    const uint32_t *idx;
    uint32_t first, count;
    const fl_draw_range *ranges;
    int range_count;
    fl_threads *pool;
    int keep;   /* 1: remember the inputs (the same again is the same buffer) */
    fl_raster_scratch *scratch;   /* NULL: the raster's own */
    int windowed;   /* 1: the buffer only over the triangles' boxes (fl_raster_depths; nothing reads it but fl_raster_moments) */
} geom;

static fl_status draw(fl_raster *r, const geom *g, const float *mvp, int w, int h, int *drawn, int dirty[4])
{
    const fl_draw_range *ranges = g->ranges;
    const uint32_t *indices = g->idx;
    *drawn = 0;
    if (g->windowed) r->windowed = 1, r->w = w, r->h = h;   /* (its buffer is made below, the window's size) */
    if (!g->windowed && (r->w != w || r->h != h)) {
        free(r->id), free(r->depth);
        size_t n = (size_t)w * (size_t)h;
        r->id = malloc(n * 4), r->depth = malloc(n * 4);
        if (!r->id || !r->depth) { free(r->id), free(r->depth), r->id = r->depth = NULL, r->w = r->h = 0; return fl_fail(FL_E_NOMEM, "visibility: out of memory (%dx%d)", w, h); }
        r->w = w, r->h = h, r->last_ok = 0, r->ox = r->oy = 0, r->pw = w, r->ph = h, r->room = n;
        int all[4] = {0, 0, w - 1, h - 1};
        clear_box(r, all);
        memcpy(r->box, all, sizeof all);   /* the whole texture is uploaded once */
    }
    if (r->nv < g->nv) {
        free(r->v);
        if (!(r->v = malloc((size_t)g->nv * sizeof *r->v))) { r->nv = 0; return fl_fail(FL_E_NOMEM, "visibility: out of memory"); }
        r->nv = g->nv;
    }
    uint32_t n = 0;   /* the triangles in draw order: fl_pass_visible.c's draw_ids, one range per material slot */
    for (int i = 0; ranges && i < g->range_count && i < FL_VISIBLE_SLOTS; i++)
        if (!ranges[i].hidden) n += ranges[i].count / 3;
    if (!ranges) n = g->count / 3;
    fl_raster_scratch *sc = g->scratch ? g->scratch : &r->own;
    r->used = sc;
    if (sc->nt < n) {
        free(sc->tri), free(sc->tb), free(sc->tf);
        sc->tri = malloc((size_t)n * 2 * sizeof(uint32_t) + 8), sc->tb = malloc((size_t)n * sizeof(tri_box) + 8);
        sc->tf = aligned_alloc(64, (size_t)n * sizeof(tri_slot) + 64);
        sc->nt = sc->tri && sc->tb && sc->tf ? n : 0;
        if (!sc->nt) return fl_fail(FL_E_NOMEM, "visibility: out of memory (%u triangles)", n);
    }
    sc->tid = sc->tri + sc->nt;
    n = 0;
    if (!ranges)
        for (uint32_t t = g->first / 3; t < (g->first + g->count) / 3; t++) sc->tri[n] = t, sc->tid[n++] = t * FL_VISIBLE_SLOTS + 1u;
    for (int i = 0; ranges && i < g->range_count && i < FL_VISIBLE_SLOTS; i++) {
        if (ranges[i].hidden) continue;
        for (uint32_t t = ranges[i].first / 3, e = t + ranges[i].count / 3; t < e; t++)
            sc->tri[n] = t, sc->tid[n++] = t * FL_VISIBLE_SLOTS + (uint32_t)i + 1u;
    }
    size_t pos_bytes = (size_t)g->nv * 3 * sizeof(float);
    r->idx = indices, r->ident = !ranges && g->first == 0;
    if (r->last_ok && g->keep && r->last_idx == indices && r->last_n == n && r->last_nv == g->nv && r->last_scalar == raster_scalar &&
        !memcmp(r->last_mvp, mvp, sizeof r->last_mvp) && !memcmp(r->last_pos, g->pos, pos_bytes)) {
        dirty[0] = dirty[1] = 1, dirty[2] = dirty[3] = 0;   /* nothing moved: the textures hold it already */
        *drawn = 1;
        return FL_OK;
    }
    r->last_ok = 0;
    job jb = {0}, *j = &jb;
    j->pos = g->pos, j->mvp = mvp, j->idx = indices, j->v = r->v, j->nv = g->nv;
    j->n = n, j->tri = sc->tri, j->id = sc->tid, j->tb = sc->tb, j->tf = sc->tf;
    j->w = w, j->h = h, j->shift = 0;
    while ((j->shift < 30) && (BANDS << j->shift) < h) j->shift++;
    j->rows = 1 << j->shift;
#ifdef RASTER_AVX2
    static int have = -1;   /* the widest small-triangle rows this CPU has: 16 (AVX-512F), 8 (AVX2), 0 */
    if (have < 0) {
        __builtin_cpu_init();
        int fma = __builtin_cpu_supports("fma");
        have = fma && __builtin_cpu_supports("avx512f") ? 16 : fma && __builtin_cpu_supports("avx2") ? 8 : 0;
    }
    j->fast = raster_scalar == 1 ? 0 : raster_scalar == 2 && have > 8 ? 8 : have;
#endif
#ifdef RASTER_AVX2
    fl_threads_run(g->pool, (int)j->nv, 4096, j->fast == 16 ? vertices16 : vertices, j);
#else
    fl_threads_run(g->pool, (int)j->nv, 4096, vertices, j);
#endif
    if (atomic_load(&j->outside)) return FL_OK;
    fl_threads_run(g->pool, (int)n, 4096, boxes, j);
    /* each triangle into the list of every band its box reaches, in draw order */
    uint32_t at[BANDS + 1] = {0}, fill[BANDS];
    int win[4] = {1 << 30, 1 << 30, -1, -1};   /* the union of the boxes */
    for (uint32_t t = 0; t < n; t++) {
        const tri_box *q = &sc->tb[t];
        if (q->y0 > q->y1) continue;
        for (int b = q->y0 >> j->shift; b <= q->y1 >> j->shift; b++) at[b + 1]++;
        if (g->windowed) grow_box(win, q->x0, q->y0, q->x1, q->y1);
    }
    if (g->windowed) {   /* the buffer over that union alone, all of it cleared by the bands (its rows' pitch changes) */
        if (win[0] > win[2]) win[0] = win[1] = 0, win[2] = win[3] = -1;
        size_t need = (size_t)(win[2] - win[0] + 1) * (size_t)(win[3] - win[1] + 1);
        if (r->room < need) {
            free(r->id), free(r->depth);
            r->id = malloc(need * 4), r->depth = malloc(need * 4);
            r->room = r->id && r->depth ? need : 0;
            if (!r->room) { free(r->id), free(r->depth), r->id = r->depth = NULL; return fl_fail(FL_E_NOMEM, "shadow raster: out of memory (%zu pixels)", need); }
        }
        r->ox = win[0], r->oy = win[1], r->pw = win[2] - win[0] + 1, r->ph = win[3] - win[1] + 1;
        memcpy(r->box, win, sizeof win);   /* (the bands clear it: the last draw's pixels are at another pitch) */
    }
    j->out_id = r->id, j->out_depth = r->depth, j->ox = r->ox, j->oy = r->oy, j->pitch = (size_t)r->pw;
    for (int b = 0; b < BANDS; b++) at[b + 1] += at[b];
    if (sc->nbin < at[BANDS]) {
        free(sc->bin);
        if (!(sc->bin = malloc((size_t)at[BANDS] * 4 + 4))) { sc->nbin = 0; return fl_fail(FL_E_NOMEM, "visibility: out of memory"); }
        sc->nbin = at[BANDS];
    }
    memcpy(fill, at, sizeof fill);
    for (uint32_t t = 0; t < n; t++)
        for (int b = sc->tb[t].y0 >> j->shift; sc->tb[t].y0 <= sc->tb[t].y1 && b <= sc->tb[t].y1 >> j->shift; b++) sc->bin[fill[b]++] = t;
    j->bin = sc->bin, j->bin_at = at;
    int prev[4];
    memcpy(prev, r->box, sizeof prev);
    memcpy(j->clear, prev, sizeof prev);
    fl_threads_run(g->pool, BANDS, 1, band, j);
    int *b = r->box;
    b[0] = b[1] = 1 << 30, b[2] = b[3] = -1;
    for (int k = 0; k < BANDS; k++) {
        const int *q = j->box[k];
        if (q[0] <= q[2]) grow_box(b, q[0], q[1], q[2], q[3]);
    }
    /* what changed: the last box (cleared) and this one */
    memcpy(dirty, b, 4 * sizeof(int));
    if (prev[0] <= prev[2]) {
        if (b[0] > b[2]) memcpy(dirty, prev, sizeof prev);
        else grow_box(dirty, prev[0], prev[1], prev[2], prev[3]);
    }
    *drawn = 1;
    float *keep = !g->keep ? NULL : r->last_nv >= g->nv && r->last_pos ? r->last_pos : realloc(r->last_pos, pos_bytes + 4);
    if (keep) {   /* without room the next draw simply draws again */
        r->last_pos = keep, memcpy(keep, g->pos, pos_bytes), memcpy(r->last_mvp, mvp, sizeof r->last_mvp);
        r->last_idx = indices, r->last_n = n, r->last_nv = g->nv, r->last_scalar = raster_scalar, r->last_ok = 1;
    }
    return FL_OK;
}

static fl_raster *raster_of(fl_raster **rp)
{
    if (!*rp) *rp = calloc(1, sizeof **rp);
    if (!*rp) fl_fail(FL_E_NOMEM, "visibility: out of memory");
    return *rp;
}

fl_status fl_raster_ids(fl_raster **rp, const fl_frame *fr, const uint32_t *indices, int w, int h, int *drawn, int dirty[4])
{
    geom g = {fr->displaced_px, fr->vertex_count, indices, fr->first_index, fr->index_count, fr->ranges, fr->range_count, fr->pool, 1,
              fr->raster_scratch, 0};
    *drawn = 0;
    return raster_of(rp) ? draw(*rp, &g, fr->view->mvp, w, h, drawn, dirty) : FL_E_NOMEM;
}

/* The light view's geometry in r->lpos / r->lidx: the face's vertices and index range, then each part's
 * vertices placed by its matrix as parts.vert places them (u_model · (p, 1), sums in column order;
 * w stays 1, so u_mvp · that is the face's vertex formula) and its indices after the vertices before.
 * 0: a matrix whose last row is not (0, 0, 0, 1) (w would not be 1: the GL draws the map). */
static int light_geometry(fl_raster *r, const fl_frame *fr, const uint32_t *indices, const fl_raster_part *parts, int np,
                          uint32_t *nv, uint32_t *ni)
{
    size_t v = fr->vertex_count, n = fr->index_count;
    for (int i = 0; i < np; i++) {
        const float *m = parts[i].model;
        if (m[3] != 0.0f || m[7] != 0.0f || m[11] != 0.0f || m[15] != 1.0f) return 0;
        v += parts[i].nv, n += parts[i].ni;
    }
    if (v > UINT32_MAX / 3 || n > UINT32_MAX / 2) return 0;
    if (r->lpos_room < 3 * v) {
        float *q = realloc(r->lpos, 3 * v * sizeof(float));
        if (!q) return -1;
        r->lpos = q, r->lpos_room = (uint32_t)(3 * v);
    }
    if (r->lidx_room < n) {
        uint32_t *q = realloc(r->lidx, n * sizeof(uint32_t));
        if (!q) return -1;
        r->lidx = q, r->lidx_room = (uint32_t)n;
    }
    memcpy(r->lpos, fr->displaced_px, (size_t)fr->vertex_count * 3 * sizeof(float));
    memcpy(r->lidx, indices + fr->first_index, (size_t)fr->index_count * sizeof(uint32_t));
    v = fr->vertex_count, n = fr->index_count;
    for (int i = 0; i < np; i++) {
        const float *m = parts[i].model;
        for (uint32_t k = 0; k < parts[i].nv; k++) {
            const float *a = parts[i].pos + 3 * (size_t)k;
            float *o = r->lpos + 3 * (v + k);
            for (int c = 0; c < 3; c++) o[c] = m[c] * a[0] + m[4 + c] * a[1] + m[8 + c] * a[2] + m[12 + c];
        }
        for (uint32_t k = 0; k < parts[i].ni; k++) r->lidx[n + k] = parts[i].idx[k] + (uint32_t)v;
        v += parts[i].nv, n += parts[i].ni;
    }
    *nv = (uint32_t)v, *ni = (uint32_t)n;
    return 1;
}

fl_status fl_raster_depths(fl_raster **rp, const fl_frame *fr, const float mvp[16], const uint32_t *indices, const fl_raster_part *parts,
                           int np, int size, int *drawn)
{
    int dirty[4];
    uint32_t nv = 0, ni = 0;
    *drawn = 0;
    fl_raster *r = raster_of(rp);
    if (!r) return FL_E_NOMEM;
    int ok = light_geometry(r, fr, indices, parts, np, &nv, &ni);
    if (ok < 0) return fl_fail(FL_E_NOMEM, "shadow raster: out of memory (%d parts)", np);
    if (!ok) return FL_OK;
    geom g = {r->lpos, nv, r->lidx, 0, ni, NULL, 0, fr->pool, 0, fr->raster_scratch, 1};
    return draw(r, &g, mvp, size, size, drawn, dirty);
}

/* ---- vsm_depth.frag's moments of the pixels drawn (the shadow pass's face and parts on the CPU) --
 * z = gl_FragCoord.z as the depth test's (the winning triangle's plane at the pixel centre, fused);
 * dFdx/dFdy as llvmpipe's (fine: the difference across the pixel's own row / column of its 2×2
 * quad, the quad's other pixels evaluated on the same triangle's plane, as its helper lanes);
 * then z² + ¼(dx² + dy²), each operation rounded (no fusing). Nothing drawn: the clear (1, 1). */
typedef struct moments_job {
    const fl_raster *r;
    int box[4];
    size_t pitch;   /* RG texels per row of out */
    float *out;     /* rows of the box, RG */
} moments_job;

static inline float plane_z(const tri_setup *q, int x, int y) { return fused(q->dzdy, (float)y, fused(q->dzdx, (float)x, q->z0)); }

/* triangle t's depth plane (its setup, as the raster made it, where it has one) */
static void plane_of(const fl_raster *r, uint32_t t, tri_setup *q)
{
    const tri_fast *f = &r->used->tf[t].f;
    if (r->ident && f->fast) {
        q->dzdx = f->dzdx, q->dzdy = f->dzdy, q->z0 = f->z0;
        return;
    }
    const uint32_t *i = r->idx + 3 * (size_t)t;
    const rvert *a = &r->v[i[0]], *bb = &r->v[i[1]], *c = &r->v[i[2]];
    int64_t area = (int64_t)(a->x - bb->x) * (c->y - a->y) - (int64_t)(c->x - a->x) * (a->y - bb->y);
    const rvert *v[3] = {area < 0 ? bb : a, area < 0 ? a : bb, c};   /* as corners() */
    setup(v, q);
}

static inline void moment(const tri_setup *q, int x, int y, float o[2])
{
    const int x0 = x & ~1, y0 = y & ~1;
    const float z = plane_z(q, x, y);
    const float dx = plane_z(q, x0 + 1, y) - plane_z(q, x0, y), dy = plane_z(q, x, y0 + 1) - plane_z(q, x, y0);
    o[0] = z, o[1] = z * z + 0.25f * (dx * dx + dy * dy);
}

/* rows [b, e) of the box from texel x on */
static void moments_span(const moments_job *j, int b, int e, int x_from)
{
    const fl_raster *r = j->r;
    for (int y = j->box[1] + b; y < j->box[1] + e; y++) {
        float *o = j->out + 2 * ((size_t)(y - j->box[1]) * j->pitch + (size_t)(x_from - j->box[0]));
        const int row = y >= r->oy && y < r->oy + r->ph;   /* (outside the raster's window nothing was drawn) */
        const uint32_t *id = row ? r->id + (size_t)(y - r->oy) * (size_t)r->pw : NULL;
        uint32_t last = 0;
        tri_setup q = {0};
        for (int x = x_from; x <= j->box[2]; x++, o += 2) {
            uint32_t t = row && x >= r->ox && x < r->ox + r->pw ? id[x - r->ox] : 0;
            if (!t) { o[0] = o[1] = 1.0f; continue; }
            if (t != last) plane_of(r, (t - 1u) / FL_VISIBLE_SLOTS, &q), last = t;   /* (runs of texels share it) */
            moment(&q, x, y, o);
        }
    }
}

static void moments_rows(void *ctx, int b, int e) { moments_span(ctx, b, e, ((const moments_job *)ctx)->box[0]); }

#ifdef RASTER_AVX2
/* moments_rows() 16 texels at a time (AVX-512F): the plane from the raster's setup (gathered), the
 * same operations (the fused ones as llvmpipe's FMA); texels on a triangle without one (large) by moment() */
__attribute__((target("avx512f"))) static void moments_rows16(void *ctx, int b, int e)
{
    const moments_job *j = ctx;
    const fl_raster *r = j->r;
    const int *tf = (const int *)r->used->tf;
    const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15), zero = _mm512_setzero_si512();
    const __m512i lo = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
    const __m512i hi = _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
    const __m512d slots = _mm512_set1_pd((double)FL_VISIBLE_SLOTS);
    const __m512 one = _mm512_set1_ps(1.0f), quarter = _mm512_set1_ps(0.25f);
    for (int y = j->box[1] + b; y < j->box[1] + e; y++) {
        float *o = j->out + 2 * (size_t)(y - j->box[1]) * j->pitch;
        const int row = y >= r->oy && y < r->oy + r->ph;   /* (outside the raster's window nothing was drawn) */
        const uint32_t *id = row ? r->id + (size_t)(y - r->oy) * (size_t)r->pw : NULL;
        const __m512 Y = _mm512_set1_ps((float)y), Y0 = _mm512_set1_ps((float)(y & ~1)), Y1 = _mm512_set1_ps((float)((y & ~1) + 1));
        uint32_t last = 0;
        tri_setup q = {0};
        for (int x = j->box[0]; x <= j->box[2]; x += 16, o += 32) {
            int n = j->box[2] - x + 1 < 16 ? j->box[2] - x + 1 : 16;
            __mmask16 valid = (__mmask16)((1u << n) - 1u);
            int l0 = r->ox - x, l1 = r->ox + r->pw - x;   /* the lanes in the window: [l0, l1) */
            l0 = l0 < 0 ? 0 : l0, l1 = l1 > n ? n : l1;
            __mmask16 inw = row && l0 < l1 ? (__mmask16)(((1u << l1) - 1u) & ~((1u << l0) - 1u)) : 0;
            __m512i ids = inw ? _mm512_maskz_loadu_epi32(inw, id + (x - r->ox)) : zero;   /* (lanes off it are not read) */
            __mmask16 on = _mm512_mask_cmpneq_epi32_mask(valid, ids, zero);
            __m512 z = one, m2 = one;
            if (on) {
                __m512i a = _mm512_sub_epi32(ids, _mm512_set1_epi32(1));   /* t = (id − 1) / slots, exactly (in double) */
                __m256i t_lo = _mm512_cvttpd_epi32(_mm512_div_pd(_mm512_cvtepi32_pd(_mm512_castsi512_si256(a)), slots));
                __m256i t_hi = _mm512_cvttpd_epi32(_mm512_div_pd(_mm512_cvtepi32_pd(_mm512_extracti64x4_epi64(a, 1)), slots));
                __m512i t16 = _mm512_slli_epi32(_mm512_inserti64x4(_mm512_castsi256_si512(t_lo), t_hi, 1), 4);   /* 16 ints per slot */
                __m512i fast = _mm512_mask_i32gather_epi32(zero, on, _mm512_add_epi32(t16, _mm512_set1_epi32(15)), tf, 4);
                __mmask16 slow = r->ident ? _mm512_mask_cmpeq_epi32_mask(on, fast, zero) : on;
                __m512 dzdx = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), on, _mm512_add_epi32(t16, _mm512_set1_epi32(9)), tf, 4);
                __m512 dzdy = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), on, _mm512_add_epi32(t16, _mm512_set1_epi32(10)), tf, 4);
                __m512 z0 = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), on, _mm512_add_epi32(t16, _mm512_set1_epi32(11)), tf, 4);
                __m512i xi = _mm512_add_epi32(_mm512_set1_epi32(x), lane), xe = _mm512_andnot_si512(_mm512_set1_epi32(1), xi);
                __m512 X = _mm512_cvtepi32_ps(xi), X0 = _mm512_cvtepi32_ps(xe), X1 = _mm512_cvtepi32_ps(_mm512_add_epi32(xe, _mm512_set1_epi32(1)));
                __m512 zx = _mm512_fmadd_ps(dzdx, X, z0);
                __m512 zc = _mm512_fmadd_ps(dzdy, Y, zx);
                __m512 dx = _mm512_sub_ps(_mm512_fmadd_ps(dzdy, Y, _mm512_fmadd_ps(dzdx, X1, z0)), _mm512_fmadd_ps(dzdy, Y, _mm512_fmadd_ps(dzdx, X0, z0)));
                __m512 dy = _mm512_sub_ps(_mm512_fmadd_ps(dzdy, Y1, zx), _mm512_fmadd_ps(dzdy, Y0, zx));
                __m512 s = _mm512_mul_ps(quarter, _mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)));
                z = _mm512_mask_mov_ps(one, on, zc), m2 = _mm512_mask_mov_ps(one, on, _mm512_add_ps(_mm512_mul_ps(zc, zc), s));
                if (slow) {   /* (written below, after the lanes' store) */
                    _mm512_mask_storeu_ps(o, (__mmask16)(n >= 8 ? 0xffff : (1u << 2 * n) - 1u), _mm512_permutex2var_ps(z, lo, m2));
                    if (n > 8) _mm512_mask_storeu_ps(o + 16, (__mmask16)((1u << 2 * (n - 8)) - 1u), _mm512_permutex2var_ps(z, hi, m2));
                    for (unsigned m = slow; m; m &= m - 1) {   /* (a large triangle's runs share its plane) */
                        int l = __builtin_ctz(m);
                        uint32_t t = id[x + l - r->ox];
                        if (t != last) plane_of(r, (t - 1u) / FL_VISIBLE_SLOTS, &q), last = t;
                        moment(&q, x + l, y, o + 2 * l);
                    }
                    continue;
                }
            }
            _mm512_mask_storeu_ps(o, (__mmask16)(n >= 8 ? 0xffff : (1u << 2 * n) - 1u), _mm512_permutex2var_ps(z, lo, m2));
            if (n > 8) _mm512_mask_storeu_ps(o + 16, (__mmask16)((1u << 2 * (n - 8)) - 1u), _mm512_permutex2var_ps(z, hi, m2));
        }
    }
}
#endif

static int moments_scalar;
int fl_raster_moments_set_scalar(int on) { int was = moments_scalar; moments_scalar = on; return was; }

void fl_raster_moments(const fl_raster *r, const int box[4], size_t pitch, fl_threads *pool, float *out)
{
    moments_job j = {r, {box[0], box[1], box[2], box[3]}, pitch, out};
    if (j.box[0] > j.box[2] || j.box[1] > j.box[3]) return;
    fl_task_fn fn = moments_rows;
#ifdef RASTER_AVX2
    static int have = -1;
    if (have < 0) __builtin_cpu_init(), have = __builtin_cpu_supports("avx512f") ? 1 : 0;
    if (have && !moments_scalar) fn = moments_rows16;
#endif
    fl_threads_run(pool, j.box[3] - j.box[1] + 1, 8, fn, &j);
}

size_t fl_raster_bytes(const fl_raster *r)
{
    if (!r) return 0;
    return sizeof *r + r->room * 8 + (size_t)r->nv * sizeof *r->v +
           fl_raster_scratch_bytes(&r->own) +
           (r->last_pos ? (size_t)r->last_nv * 3 * sizeof(float) : 0) +
           ((size_t)r->lpos_room + r->lidx_room) * 4;
}

const uint32_t *fl_raster_id_px(const fl_raster *r) { return r->id; }
const uint32_t *fl_raster_depth_px(const fl_raster *r) { return r->depth; }
void fl_raster_box(const fl_raster *r, int box[4]) { memcpy(box, r->box, sizeof r->box); }
void fl_raster_invalidate(fl_raster *r)
{
    if (r) r->box[0] = r->box[1] = 0, r->box[2] = r->w - 1, r->box[3] = r->h - 1, r->last_ok = 0;
}

