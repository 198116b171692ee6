/* fl_skin_sim_tiles.c: stage 3 on the CPU at real-time cost (issue 7). The same sub-step as
 * fl_sim_step_cpu — the same operations in the same order, so a stepped texel gets the same
 * bits — but only over the 8×8 tiles that hold chart texels, with the neighbour tests
 * (bounds, same chart) precomputed as a 12-bit mask per texel, four channels per vector
 * operation, tiles shared among threads, and tiles at rest asleep:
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

enum { T = 8 };
#define IN_CHART 0x8000u

typedef float v4 __attribute__((vector_size(16)));

struct fl_sim_grid {
    int w, h, tx, ty;
    uint16_t *mask;           /* per texel: bit j = spring j joins a texel of the same chart; IN_CHART */
    int ntiles;               /* tiles holding chart texels */
    int *tile;                /* their indices (ty·tx order) */
    int *slot;                /* tx·ty: index into `tile`, or −1 */
    uint8_t *awake, *quiet;   /* per slot */
    int *run;                 /* slots stepped this sub-step */
    int nrun;
};

static const int OFF[12][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}, {1, 1}, {-1, 1}, {1, -1}, {-1, -1},
                               {2, 0}, {-2, 0}, {0, 2}, {0, -2}};

void fl_sim_grid_free(fl_sim_grid *g)
{
    if (!g) return;
    free(g->mask), free(g->tile), free(g->slot), free(g->awake), free(g->quiet), free(g->run);
    free(g);
}

fl_status fl_sim_grid_create(int w, int h, const float *chart, fl_sim_grid **out)
{
    if (!out || !chart || w < 1 || h < 1) return fl_fail(FL_E_ARGUMENT, "fl_sim_grid_create: bad arguments");
    *out = NULL;
    fl_sim_grid *g = calloc(1, sizeof *g);
    if (!g) return fl_fail(FL_E_NOMEM, "fl_sim_grid_create: out of memory");
    g->w = w, g->h = h, g->tx = (w + T - 1) / T, g->ty = (h + T - 1) / T;
    size_t texels = (size_t)w * (size_t)h, nt = (size_t)g->tx * (size_t)g->ty;
    g->mask = calloc(texels, sizeof *g->mask);
    g->slot = malloc(nt * sizeof *g->slot);
    g->tile = malloc(nt * sizeof *g->tile);
    g->awake = calloc(nt, 1), g->quiet = calloc(nt, 1);
    g->run = malloc(nt * sizeof *g->run);
    if (!g->mask || !g->slot || !g->tile || !g->awake || !g->quiet || !g->run) {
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
            size_t t = (size_t)(y / T) * (size_t)g->tx + (size_t)(x / T);
            if (g->slot[t] < 0) g->slot[t] = 0;   /* marked; numbered below in tile order */
        }
    for (size_t t = 0; t < nt; t++)
        if (g->slot[t] >= 0) g->slot[t] = g->ntiles, g->tile[g->ntiles] = (int)t, g->awake[g->ntiles] = 1, g->ntiles++;
    *out = g;
    return FL_OK;
}

int fl_sim_grid_tiles(const fl_sim_grid *g) { return g ? g->ntiles : 0; }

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
        int t = g->tile[s], bx = (t % g->tx) * T, by = (t / g->tx) * T;
        int nx = g->w - bx < T ? g->w - bx : T, ny = g->h - by < T ? g->h - by : T;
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
    float e, gamma, h2m, max_move, tol, k[3];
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
/* Four texels (one row, x..x+3) per 512-bit operation: the same operations per channel as
 * step_texel, the per-texel spring masks as lane masks; a texel the clamp touches, or a
 * NaN, is redone by step_texel. */
__attribute__((target("avx512f"))) static float step_quad(const job *jb, const ptrdiff_t *qoff, size_t i, float worst)
{
    const float *Ep = jb->E + 4 * i, *Dq = jb->D + 4 * i;
    const uint16_t *mk = jb->g->mask + i;
    __m512i lanes = _mm512_set_epi32(mk[3], mk[3], mk[3], mk[3], mk[2], mk[2], mk[2], mk[2], mk[1], mk[1], mk[1], mk[1],
                                     mk[0], mk[0], mk[0], mk[0]);
    __m512 Ei = _mm512_loadu_ps(Ep), Di = _mm512_loadu_ps(Dq), Dpi = _mm512_loadu_ps(jb->Dp + 4 * i);
    __m512 F = _mm512_setzero_ps();
    for (int j = 0; j < 12; j++) {
        __mmask16 on = _mm512_test_epi32_mask(lanes, _mm512_set1_epi32(1 << j));
        if (!on) continue;
        __m512 d = _mm512_sub_ps(_mm512_sub_ps(_mm512_loadu_ps(Dq + qoff[j]), Di),
                                 _mm512_sub_ps(_mm512_loadu_ps(Ep + qoff[j]), Ei));
        F = _mm512_mask_add_ps(F, on, F, _mm512_mul_ps(_mm512_set1_ps(jb->k[j >> 2]), d));
    }
    __m512 move = _mm512_mul_ps(_mm512_set1_ps(jb->gamma), _mm512_sub_ps(Di, Dpi));
    move = _mm512_add_ps(move, _mm512_mul_ps(_mm512_set1_ps(jb->e), _mm512_sub_ps(Ei, Di)));
    move = _mm512_add_ps(move, _mm512_mul_ps(_mm512_set1_ps(jb->h2m), F));
    __m512 sq = _mm512_mul_ps(move, move);   /* len2 = (m0² + m1²) + m2² in lane 0 of each texel */
    __m512 len2 = _mm512_add_ps(_mm512_add_ps(sq, _mm512_permute_ps(sq, 0x01)), _mm512_permute_ps(sq, 0x02));
    __m512 len = _mm512_sqrt_ps(len2);
    __mmask16 chart = _mm512_test_epi32_mask(lanes, _mm512_set1_epi32(IN_CHART));
    __mmask16 redo = (_mm512_cmp_ps_mask(len, _mm512_set1_ps(jb->max_move), _CMP_GT_OQ) |
                      _mm512_cmp_ps_mask(len, len, _CMP_UNORD_Q)) & chart & 0x1111;
    __m512 o = _mm512_add_ps(Di, move);      /* scale = 1: move·1 = move */
    o = _mm512_mask_blend_ps((__mmask16)(~chart | 0x8888), o, Ei);   /* A = E.a; outside the charts D = E */
    _mm512_storeu_ps(jb->Dn + 4 * i, o);
    __mmask16 rgb = chart & 0x7777;
    __m512 a = _mm512_abs_ps(_mm512_sub_ps(o, Ei)), b = _mm512_abs_ps(move);
    float wq = _mm512_mask_reduce_max_ps(rgb, _mm512_max_ps(a, b));
    if (rgb && wq > worst) worst = wq;
    for (int t = 0; t < 4; t++)
        if (redo >> (4 * t) & 1) worst = step_texel(jb, qoff, jb->kv, i + (size_t)t, worst);
    return worst;
}
#endif

static void step_tiles(void *ctx, int r0, int r1)
{
    const job *jb = ctx;
    const fl_sim_grid *g = jb->g;
    const int w = g->w;
    const ptrdiff_t qoff[12] = {4, -4, 4 * (ptrdiff_t)w, -4 * (ptrdiff_t)w, 4 + 4 * (ptrdiff_t)w, -4 + 4 * (ptrdiff_t)w,
                                4 - 4 * (ptrdiff_t)w, -4 - 4 * (ptrdiff_t)w, 8, -8, 8 * (ptrdiff_t)w, -8 * (ptrdiff_t)w};
    const v4 *kv = jb->kv;
    for (int r = r0; r < r1; r++) {
        int s = g->run[r], t = g->tile[s], bx = (t % g->tx) * T, by = (t / g->tx) * T;
        int nx = w - bx < T ? w - bx : T, ny = g->h - by < T ? g->h - by : T;
        float worst = 0.0f;
        for (int y = by; y < by + ny; y++) {
            int x = bx;
#ifdef FL_HAVE_AVX512
            if (jb->wide)
                for (; x + 4 <= bx + nx; x += 4) worst = step_quad(jb, qoff, (size_t)y * (size_t)w + (size_t)x, worst);
#endif
            for (; x < bx + nx; x++) worst = step_texel(jb, qoff, kv, (size_t)y * (size_t)w + (size_t)x, worst);
        }
        ((fl_sim_grid *)g)->quiet[s] = worst <= jb->tol;
    }
}

static void snap_tiles(void *ctx, int r0, int r1)
{
    const job *jb = ctx;
    const fl_sim_grid *g = jb->g;
    for (int r = r0; r < r1; r++) {
        int t = g->tile[jb->snap_list[r]], bx = (t % g->tx) * T, by = (t / g->tx) * T;
        int nx = g->w - bx < T ? g->w - bx : T, ny = g->h - by < T ? g->h - by : T;
        for (int y = by; y < by + ny; y++) {
            size_t i = ((size_t)y * (size_t)g->w + (size_t)bx) * 4;
            for (int k = 0; k < 3; k++) memcpy(jb->snap[k] + i, jb->E + i, (size_t)nx * 16);
        }
    }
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
    for (int c = 0; c < 3; c++) jb.kv[c] = (v4){jb.k[c], jb.k[c], jb.k[c], jb.k[c]};
#ifdef FL_HAVE_AVX512
    static int avx512 = -1;
    if (avx512 < 0) __builtin_cpu_init(), avx512 = __builtin_cpu_supports("avx512f");
    jb.wide = avx512;
#endif
    g->nrun = 0;
    for (int s = 0; s < g->ntiles; s++) {
        g->quiet[s] = 1;
        if (near_awake(g, s)) g->run[g->nrun++] = s;
    }
    fl_threads_run(threads, g->nrun, 4, step_tiles, &jb);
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
