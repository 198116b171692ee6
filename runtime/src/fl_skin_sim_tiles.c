/* fl_skin_sim_tiles.c: stage 3 on the CPU at real-time cost (issue 7). The sub-step of
 * fl_sim_step_cpu, only over the 8×8 tiles that hold chart texels, with the neighbour tests
 * (bounds, same chart) precomputed as masks, tiles shared among threads, and tiles at rest
 * asleep. The plain C step (no AVX-512) has fl_sim_step_cpu's operations in its order: the
 * same bits. The AVX-512 step (four texels × four channels per operation) writes the spring
 * force through the deviation X = D − E, computed once per texel and sub-step (per tile row, just
 * before its rows are stepped, into a buffer of its 8 + 4 rows that stays in cache):
 *   F = Σ_j k_j·((D_q − D_i) − (E_q − E_i)) = Σ_j k_j·X_q − K_i·X_i,  K_i = Σ_j k_j (exact),
 * one load and one fused multiply-add per spring instead of two loads and four operations;
 * the rest of the sub-step keeps the reference's operations. Only F's rounding differs, and
 * F enters scaled by h²/m (≈ 3e-4 at 60 Hz, one sub-step): a few float ulps of D (test_fast_paths states
 * the bound). Tiles at rest:
 *   a tile whose texels all have |D − E| ≤ tol and |D − D_prev| ≤ tol after a sub-step, with
 *   all 8 neighbouring tiles at rest too, is snapped to D = D_prev = D_next = E and skipped
 *   until a neighbour wakes (springs reach 2 texels, less than a tile) or E changes under it
 *   (fl_sim_grid_wake). A sleeping tile feels no force: its own and its neighbours' D − E
 *   are zero. */
#include "fl_internal.h"
#include "fl_threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define FL_HAVE_AVX512 1
#endif

enum { T = 8, GROUP = 32 };   /* tile side; tiles of one tile row stepped together, row by row */
#define IN_CHART 0x8000u

typedef float v4 __attribute__((vector_size(16)));

struct fl_sim_grid {
    int w, h, tx, ty, qw;     /* qw: quads (4 texels of a row, x % 4 = 0) per row */
    int wide;                 /* the AVX-512 step runs (qmask, K, X exist only then) */
    uint16_t *mask;           /* per texel: bit j = spring j joins a texel of the same chart; IN_CHART */
    uint16_t *qmask;          /* per quad, 16: lane masks (4 per texel) of springs 0–11, IN_CHART, then 1 where
                                 all 13 are full (an interior quad: its springs need no masks) */
    float *K;                 /* per texel: Σ k_j over its springs (for the k values of the last step) */
    float K_for[3];           /* the k_struct, k_shear, k_flex K was summed for */
    int ntiles;               /* tiles holding chart texels */
    int *tile;                /* their indices (ty·tx order) */
    int *slot;                /* tx·ty: index into `tile`, or −1 */
    uint8_t *awake, *quiet;   /* per slot */
    int *run;                 /* slots stepped this sub-step (in tile order) */
    int nrun;
    int *rowfirst;            /* ty + 1: run[rowfirst[q] .. rowfirst[q + 1]) lie in tile row q */
};

static const int OFF[12][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}, {1, 1}, {-1, 1}, {1, -1}, {-1, -1},
                               {2, 0}, {-2, 0}, {0, 2}, {0, -2}};

/* Tile t's first texel column (*nx columns: 8, fewer at the map's right edge); tile row q's first
 * texel row (*ny rows); both for a tile. */
static int tile_x0(const fl_sim_grid *g, int t, int *nx)
{
    int bx = (t % g->tx) * T;
    *nx = g->w - bx < T ? g->w - bx : T;
    return bx;
}

static int row_y0(const fl_sim_grid *g, int q, int *ny)
{
    int by = q * T;
    *ny = g->h - by < T ? g->h - by : T;
    return by;
}

static void tile_extent(const fl_sim_grid *g, int t, int *bx, int *by, int *nx, int *ny)
{
    *bx = tile_x0(g, t, nx), *by = row_y0(g, t / g->tx, ny);
}

void fl_sim_grid_free(fl_sim_grid *g)
{
    if (!g) return;
    free(g->mask), free(g->qmask), free(g->K), free(g->tile), free(g->slot), free(g->awake), free(g->quiet),
        free(g->run), free(g->rowfirst);
    free(g);
}

/* floats of zeros before and after X: two rows and two texels */
enum { XROWS = T + 4, XPAD = 8 };   /* rows of a tile row's X (two more above and below); texels of margin at each end */

fl_status fl_sim_grid_create(int w, int h, const float *chart, fl_sim_grid **out)
{
    if (!out || !chart || w < 1 || h < 1) return fl_fail(FL_E_ARGUMENT, "fl_sim_grid_create: bad arguments");
    *out = NULL;
    fl_sim_grid *g = calloc(1, sizeof *g);
    if (!g) return fl_fail(FL_E_NOMEM, "fl_sim_grid_create: out of memory");
    g->w = w, g->h = h, g->tx = (w + T - 1) / T, g->ty = (h + T - 1) / T, g->qw = (w + 3) / 4;
    g->wide = !fl_sim_fast_step_exact();
    size_t texels = (size_t)w * (size_t)h, nt = (size_t)g->tx * (size_t)g->ty;
    g->mask = calloc(texels, sizeof *g->mask);
    if (g->wide) {
        g->qmask = calloc((size_t)g->qw * (size_t)h * 16, sizeof *g->qmask);
        g->K = calloc(texels, sizeof *g->K);
    }
    g->slot = malloc(nt * sizeof *g->slot);
    g->tile = malloc(nt * sizeof *g->tile);
    g->awake = calloc(nt, 1), g->quiet = calloc(nt, 1);
    g->run = malloc(nt * sizeof *g->run);
    g->rowfirst = malloc(((size_t)g->ty + 1) * sizeof *g->rowfirst);
    if (!g->mask || (g->wide && (!g->qmask || !g->K)) || !g->slot || !g->tile || !g->awake || !g->quiet || !g->run ||
        !g->rowfirst) {
        fl_sim_grid_free(g);
        return fl_fail(FL_E_NOMEM, "fl_sim_grid_create: out of memory (%dx%d)", w, h);
    }
    for (size_t t = 0; t < nt; t++) g->slot[t] = -1;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            size_t i = (size_t)y * (size_t)w + (size_t)x;
            float id = chart[i];
            if (id <= 0.0f) continue;
            uint16_t m = IN_CHART;
            for (int j = 0; j < 12; j++) {
                int qx = x + OFF[j][0], qy = y + OFF[j][1];
                if (qx < 0 || qy < 0 || qx >= w || qy >= h) continue;
                if (chart[(size_t)qy * (size_t)w + (size_t)qx] == id) m |= (uint16_t)(1u << j);
            }
            g->mask[i] = m;
            uint16_t *qm = g->wide ? g->qmask + ((size_t)y * (size_t)g->qw + (size_t)(x / 4)) * 16 : NULL;
            for (int j = 0; qm && j < 13; j++)
                if (m >> (j < 12 ? j : 15) & 1) qm[j] |= (uint16_t)(0xfu << (4 * (x % 4)));
            size_t t = (size_t)(y / T) * (size_t)g->tx + (size_t)(x / T);
            if (g->slot[t] < 0) g->slot[t] = 0;   /* marked; numbered below in tile order */
        }
    for (size_t q = 0; g->wide && q < (size_t)g->qw * (size_t)h; q++) {
        uint16_t *qm = g->qmask + q * 16, all = 0xffffu;
        for (int j = 0; j < 13; j++) all &= qm[j];
        qm[13] = all == 0xffffu;
    }
    for (size_t t = 0; t < nt; t++)
        if (g->slot[t] >= 0) g->slot[t] = g->ntiles, g->tile[g->ntiles] = (int)t, g->awake[g->ntiles] = 1, g->ntiles++;
    *out = g;
    return FL_OK;
}

int fl_sim_grid_tiles(const fl_sim_grid *g) { return g ? g->ntiles : 0; }

size_t fl_sim_grid_bytes(const fl_sim_grid *g)
{
    if (!g) return 0;
    size_t texels = (size_t)g->w * (size_t)g->h, nt = (size_t)g->tx * (size_t)g->ty;
    size_t wide = g->wide ? texels * sizeof *g->K + (size_t)g->qw * (size_t)g->h * 16 * sizeof *g->qmask : 0;
    return sizeof *g + texels * sizeof *g->mask + wide + nt * (3 * sizeof(int) + 2) + ((size_t)g->ty + 1) * sizeof(int);
}

int fl_sim_grid_awake(const fl_sim_grid *g)
{
    int n = 0;
    for (int s = 0; g && s < g->ntiles; s++) n += g->awake[s];
    return n;
}

void fl_sim_grid_wake(fl_sim_grid *g, const float *E, const float *D)
{
    if (!g) return;
    for (int s = 0; s < g->ntiles; s++) {
        if (g->awake[s]) continue;
        if (!E || !D) { g->awake[s] = 1; continue; }
        int bx, by, nx, ny;
        tile_extent(g, g->tile[s], &bx, &by, &nx, &ny);
        for (int y = 0; y < ny && !g->awake[s]; y++) {
            size_t i = ((size_t)(by + y) * (size_t)g->w + (size_t)bx) * 4;
            if (memcmp(E + i, D + i, (size_t)nx * 16)) g->awake[s] = 1;   /* asleep means D = E exactly */
        }
    }
}

typedef struct job {
    const fl_sim_grid *g;
    const float *E, *D, *Dp;
    float *Dn;
    float e, gamma, h2m, max_move, max_move2, tol, k[3];   /* max_move2: max_move² · (1 − 2⁻¹⁶) */
    v4 kv[3];
    int wide;                 /* AVX-512 present: four texels per operation */
    /* tiles going to sleep: snap D, D_prev, D_next to E */
    float *snap[3];
    const int *snap_list;
} job;

static inline v4 ld(const float *p)
{
    v4 v;
    memcpy(&v, p, sizeof v);
    return v;
}

/* One texel, fl_sim_step_cpu's operations in its order (four channels per vector operation);
 * returns the tile's running max of |D' − E| and |move| (INFINITY on NaN). */
static inline float step_texel(const job *jb, const ptrdiff_t *qoff, const v4 *kv, size_t i, float worst)
{
    const float *Ep = jb->E + 4 * i, *Dq = jb->D + 4 * i;
    float *out = jb->Dn + 4 * i;
    unsigned m = jb->g->mask[i];
    if (!(m & IN_CHART)) {
        memcpy(out, Ep, 16);
        return worst;
    }
    v4 Ei = ld(Ep), Di = ld(Dq), Dpi = ld(jb->Dp + 4 * i), F = {0, 0, 0, 0};
    for (int j = 0; j < 12; j++)
        if (m >> j & 1) F += kv[j >> 2] * ((ld(Dq + qoff[j]) - Di) - (ld(Ep + qoff[j]) - Ei));
    v4 move = jb->gamma * (Di - Dpi);
    move += jb->e * (Ei - Di);
    move += jb->h2m * F;
    float len2 = 0.0f;
    len2 += move[0] * move[0];
    len2 += move[1] * move[1];
    len2 += move[2] * move[2];
    float len = sqrtf(len2);
    float scale = len > jb->max_move ? jb->max_move / len : 1.0f;
    v4 o = Di + move * scale;
    o[3] = Ei[3];
    memcpy(out, &o, 16);
    v4 dev = o - Ei;   /* at rest: close to E and hardly moving */
    for (int c = 0; c < 3; c++) {
        float a = fabsf(dev[c]), b = fabsf(move[c] * scale);
        if (a > worst) worst = a;
        if (b > worst) worst = b;
    }
    return worst == worst ? worst : INFINITY;
}

#ifdef FL_HAVE_AVX512
/* Four texels (one row, x..x+3, x % 4 = 0) per 512-bit operation: the spring force through
 * X = D − E (see the top), the rest as step_texel per channel; a texel the clamp touches, or
 * a NaN, is redone by step_texel. Returns the lanes' running max of |D' − E| and |move|
 * (rgb lanes of chart texels; the tile reduces it once). */
__attribute__((target("avx512f"))) static __m512 step_quad(const job *jb, const ptrdiff_t *qoff, size_t i, const float *Xp,
                                                           int y, int x, __m512 worst, float *wscalar)
{
    const fl_sim_grid *g = jb->g;
    const uint16_t *qm = g->qmask + ((size_t)y * (size_t)g->qw + (size_t)(x / 4)) * 16;
    __m512 Ei = _mm512_loadu_ps(jb->E + 4 * i), Di = _mm512_loadu_ps(jb->D + 4 * i), Dpi = _mm512_loadu_ps(jb->Dp + 4 * i);
    const __m512i spread = _mm512_set_epi32(3, 3, 3, 3, 2, 2, 2, 2, 1, 1, 1, 1, 0, 0, 0, 0);
    __m512 K = _mm512_permutexvar_ps(spread, _mm512_castps128_ps512(_mm_loadu_ps(g->K + i)));
    __m512 F = _mm512_setzero_ps();
    const __m512 k0 = _mm512_set1_ps(jb->k[0]), k1 = _mm512_set1_ps(jb->k[1]), k2 = _mm512_set1_ps(jb->k[2]);
    /* the springs' X (OFF's order) from one row length: addresses in registers, not qoff's loads */
    const ptrdiff_t row = 4 * (ptrdiff_t)g->w;
    const float *const at[12] = {Xp + 4,       Xp - 4,       Xp + row, Xp - row, Xp + 4 + row,  Xp - 4 + row,
                                 Xp + 4 - row, Xp - 4 - row, Xp + 8,   Xp - 8,   Xp + 2 * row, Xp - 2 * row};
    if (qm[13]) {   /* every spring of the 4 texels joins: the masked sums with all lanes on */
#pragma GCC unroll 12
        for (int j = 0; j < 12; j++) F = _mm512_fmadd_ps(j < 4 ? k0 : j < 8 ? k1 : k2, _mm512_loadu_ps(at[j]), F);
    } else {
#pragma GCC unroll 12
        for (int j = 0; j < 12; j++)
            F = _mm512_mask3_fmadd_ps(j < 4 ? k0 : j < 8 ? k1 : k2, _mm512_loadu_ps(at[j]), F, (__mmask16)qm[j]);
    }
    F = _mm512_fnmadd_ps(K, _mm512_loadu_ps(Xp), F);   /* − K_i·X_i */
    __m512 move = _mm512_mul_ps(_mm512_set1_ps(jb->gamma), _mm512_sub_ps(Di, Dpi));
    move = _mm512_add_ps(move, _mm512_mul_ps(_mm512_set1_ps(jb->e), _mm512_sub_ps(Ei, Di)));
    move = _mm512_add_ps(move, _mm512_mul_ps(_mm512_set1_ps(jb->h2m), F));
    __m512 sq = _mm512_mul_ps(move, move);   /* len2 = (m0² + m1²) + m2² in lane 0 of each texel */
    __m512 len2 = _mm512_add_ps(_mm512_add_ps(sq, _mm512_permute_ps(sq, 0x01)), _mm512_permute_ps(sq, 0x02));
    __mmask16 chart = (__mmask16)qm[12];
    /* len > max_move without the square root: len2 against max_move² a hair low, so a texel
     * at the bound goes to step_texel, which decides as the reference does */
    __mmask16 redo = (_mm512_cmp_ps_mask(len2, _mm512_set1_ps(jb->max_move2), _CMP_GT_OQ) |
                      _mm512_cmp_ps_mask(len2, len2, _CMP_UNORD_Q)) & chart & 0x1111;
    __m512 o = _mm512_add_ps(Di, move);      /* scale = 1: move·1 = move */
    o = _mm512_mask_blend_ps((__mmask16)(~chart | 0x8888), o, Ei);   /* A = E.a; outside the charts D = E */
    _mm512_storeu_ps(jb->Dn + 4 * i, o);
    __mmask16 rgb = chart & 0x7777;
    __m512 a = _mm512_abs_ps(_mm512_sub_ps(o, Ei)), b = _mm512_abs_ps(move);
    worst = _mm512_mask_max_ps(worst, rgb, _mm512_max_ps(a, b), worst);   /* a NaN lane is redone below */
    if (__builtin_expect(redo != 0, 0))
        for (int t = 0; t < 4; t++)
            if (redo >> (4 * t) & 1) *wscalar = step_texel(jb, qoff, jb->kv, i + (size_t)t, *wscalar);
    return worst;
}

/* X = D − E of rows by − 2 .. by + ny + 1 (those in the map), columns x0..x1 − 1, into Xl (XROWS
 * rows of the map's width, row by − 2 first): what the springs of rows by..by + ny − 1 read */
__attribute__((target("avx512f"))) static void deviation(const job *jb, int by, int ny, int x0, int x1, float *Xl)
{
    const fl_sim_grid *g = jb->g;
    for (int y = by - 2; y < by + ny + 2; y++) {
        if (y < 0 || y >= g->h) continue;
        size_t i = ((size_t)y * (size_t)g->w + (size_t)x0) * 4, n = (size_t)(x1 - x0) * 4, c = 0;
        float *o = Xl + ((size_t)(y - by + 2) * (size_t)g->w + (size_t)x0) * 4;
        for (; c + 16 <= n; c += 16) _mm512_storeu_ps(o + c, _mm512_sub_ps(_mm512_loadu_ps(jb->D + i + c), _mm512_loadu_ps(jb->E + i + c)));
        for (; c < n; c++) o[c] = jb->D[i + c] - jb->E[i + c];
    }
}

/* Run tiles r0..r1 (one tile row, rows by..by+ny−1), row by row; worst[r − r0] per tile. Xl:
 * scratch for the rows' X (XROWS rows of the map's width, XPAD texels of margin before and after) */
__attribute__((target("avx512f"))) static void step_group_avx512(const job *jb, const ptrdiff_t *qoff, int r0, int r1, int by,
                                                                 int ny, float *worst, float *Xl)
{
    const fl_sim_grid *g = jb->g;
    const int w = g->w;
    int nx0, nx1, x0 = tile_x0(g, g->tile[g->run[r0]], &nx0) - 2, x1 = tile_x0(g, g->tile[g->run[r1 - 1]], &nx1) + nx1 + 2;
    deviation(jb, by, ny, x0 < 0 ? 0 : x0, x1 > w ? w : x1, Xl);
    __m512 wv[GROUP];
    int bxs[GROUP], nxs[GROUP];
    for (int r = r0; r < r1; r++) wv[r - r0] = _mm512_setzero_ps(), bxs[r - r0] = tile_x0(g, g->tile[g->run[r]], &nxs[r - r0]);
    for (int y = by; y < by + ny; y++) {
        const float *Xrow = Xl + (size_t)(y - by + 2) * (size_t)w * 4;
        for (int r = r0; r < r1; r++) {
            int nx = nxs[r - r0], bx = bxs[r - r0], x = bx;
            for (; x + 4 <= bx + nx; x += 4)
                wv[r - r0] = step_quad(jb, qoff, (size_t)y * (size_t)w + (size_t)x, Xrow + 4 * (size_t)x, y, x, wv[r - r0],
                                       &worst[r - r0]);
            for (; x < bx + nx; x++) worst[r - r0] = step_texel(jb, qoff, jb->kv, (size_t)y * (size_t)w + (size_t)x, worst[r - r0]);
        }
    }
    for (int r = r0; r < r1; r++) {
        float m = _mm512_reduce_max_ps(wv[r - r0]);
        if (m > worst[r - r0]) worst[r - r0] = m;
    }
}
#endif

/* Stepping goes through a tile row texel row by texel row (its run tiles side by side), not
 * tile by tile: an 8×8 tile's rows lie a map row apart in every buffer, so tile by tile each
 * row was a new page for the prefetcher (the sub-step was waiting on memory). */
static void step_rows(void *ctx, int q0, int q1)
{
    const job *jb = ctx;
    const fl_sim_grid *g = jb->g;
    const int w = g->w;
    const ptrdiff_t qoff[12] = {4, -4, 4 * (ptrdiff_t)w, -4 * (ptrdiff_t)w, 4 + 4 * (ptrdiff_t)w, -4 + 4 * (ptrdiff_t)w,
                                4 - 4 * (ptrdiff_t)w, -4 - 4 * (ptrdiff_t)w, 8, -8, 8 * (ptrdiff_t)w, -8 * (ptrdiff_t)w};
    /* the AVX-512 step's X of one tile row (stays in cache between its rows); without the memory
     * for it, these rows take the plain step (within the same bound of the reference) */
    float *Xbuf = jb->wide ? malloc(((size_t)XROWS * (size_t)w + 2 * XPAD) * 4 * sizeof(float)) : NULL;
    for (int q = q0; q < q1; q++)
        for (int r0 = g->rowfirst[q]; r0 < g->rowfirst[q + 1]; r0 += GROUP) {
            int r1 = r0 + GROUP < g->rowfirst[q + 1] ? r0 + GROUP : g->rowfirst[q + 1];
            float worst[GROUP] = {0};
            int ny, by = row_y0(g, q, &ny);
#ifdef FL_HAVE_AVX512
            if (Xbuf) {
                step_group_avx512(jb, qoff, r0, r1, by, ny, worst, Xbuf + 4 * XPAD);
            } else
#endif
            for (int y = by; y < by + ny; y++)
                for (int r = r0; r < r1; r++) {
                    int nx, bx = tile_x0(g, g->tile[g->run[r]], &nx);
                    for (int x = bx; x < bx + nx; x++)
                        worst[r - r0] = step_texel(jb, qoff, jb->kv, (size_t)y * (size_t)w + (size_t)x, worst[r - r0]);
                }
            for (int r = r0; r < r1; r++) ((fl_sim_grid *)g)->quiet[g->run[r]] = worst[r - r0] <= jb->tol;
        }
    free(Xbuf);
}

static void snap_tiles(void *ctx, int r0, int r1)
{
    const job *jb = ctx;
    const fl_sim_grid *g = jb->g;
    for (int r = r0; r < r1; r++) {
        int bx, by, nx, ny;
        tile_extent(g, g->tile[jb->snap_list[r]], &bx, &by, &nx, &ny);
        for (int y = by; y < by + ny; y++) {
            size_t i = ((size_t)y * (size_t)g->w + (size_t)bx) * 4;
            for (int k = 0; k < 3; k++) memcpy(jb->snap[k] + i, jb->E + i, (size_t)nx * 16);
        }
    }
}

int fl_sim_fast_step_exact(void)
{
#ifdef FL_HAVE_AVX512
    static int avx512 = -1;
    if (avx512 < 0) __builtin_cpu_init(), avx512 = __builtin_cpu_supports("avx512f");
    return !avx512;
#else
    return 1;
#endif
}

/* awake or next to an awake tile */
static int near_awake(const fl_sim_grid *g, int s)
{
    int t = g->tile[s], x = t % g->tx, y = t / g->tx;
    for (int dy = -1; dy <= 1; dy++)
        for (int dx = -1; dx <= 1; dx++) {
            int qx = x + dx, qy = y + dy;
            if (qx < 0 || qy < 0 || qx >= g->tx || qy >= g->ty) continue;
            int q = g->slot[qy * g->tx + qx];
            if (q >= 0 && g->awake[q]) return 1;
        }
    return 0;
}

int fl_sim_grid_step(fl_sim_grid *g, const fl_sim_params *p, float h_dt, float tol, const float *E, float *D,
                     float *Dp, float *Dn, fl_threads *threads)
{
    if (!g || !p || !E || !D || !Dp || !Dn) return 0;
    job jb = {.g = g, .E = E, .D = D, .Dp = Dp, .Dn = Dn, .tol = tol};
    fl_sim_substep_coefficients(p, h_dt, &jb.e, &jb.gamma);
    jb.h2m = h_dt * h_dt / p->mass;
    jb.k[0] = p->k_struct, jb.k[1] = p->k_shear, jb.k[2] = p->k_flex;
    jb.max_move = p->max_move > 0.0f ? p->max_move : INFINITY;
    jb.max_move2 = jb.max_move * jb.max_move * (1.0f - 1.0f / 65536.0f);
    for (int c = 0; c < 3; c++) jb.kv[c] = (v4){jb.k[c], jb.k[c], jb.k[c], jb.k[c]};
    jb.wide = g->wide;
    g->nrun = 0;
    for (int s = 0, q = 0; s < g->ntiles; s++) {
        g->quiet[s] = 1;
        if (!near_awake(g, s)) continue;
        for (; q <= g->tile[s] / g->tx; q++) g->rowfirst[q] = g->nrun;
        g->run[g->nrun++] = s;
    }
    for (int q = g->nrun ? g->tile[g->run[g->nrun - 1]] / g->tx + 1 : 0; q <= g->ty; q++) g->rowfirst[q] = g->nrun;
#ifdef FL_HAVE_AVX512
    if (jb.wide) {
        if (g->K_for[0] != jb.k[0] || g->K_for[1] != jb.k[1] || g->K_for[2] != jb.k[2]) {   /* K for these k */
            for (size_t i = 0; i < (size_t)g->w * (size_t)g->h; i++) {
                float K = 0.0f;
                for (int j = 0; j < 12; j++) K += g->mask[i] >> j & 1 ? jb.k[j >> 2] : 0.0f;
                g->K[i] = K;
            }
            memcpy(g->K_for, jb.k, sizeof jb.k);
        }
    }
#endif
    fl_threads_run(threads, g->ty, 1, step_rows, &jb);
    /* A tile sleeps when it and every neighbour is at rest; the rest stay (or come) awake. */
    int nsnap = 0;
    for (int r = 0; r < g->nrun; r++) {
        int s = g->run[r], t = g->tile[s], x = t % g->tx, y = t / g->tx, rest = g->quiet[s];
        for (int dy = -1; dy <= 1 && rest; dy++)
            for (int dx = -1; dx <= 1 && rest; dx++) {
                int qx = x + dx, qy = y + dy;
                if (qx < 0 || qy < 0 || qx >= g->tx || qy >= g->ty) continue;
                int q = g->slot[qy * g->tx + qx];
                if (q >= 0 && !g->quiet[q]) rest = 0;
            }
        g->awake[s] = (uint8_t)!rest;
        if (rest) g->run[nsnap++] = s;   /* reuse `run` for the snap list (the stepping is over) */
    }
    int stepped = g->nrun;
    jb.snap[0] = D, jb.snap[1] = Dp, jb.snap[2] = Dn, jb.snap_list = g->run;
    fl_threads_run(threads, nsnap, 8, snap_tiles, &jb);
    return stepped;
}
