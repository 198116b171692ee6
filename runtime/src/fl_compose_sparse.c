/* fl_compose_sparse.c: stage 1 on the CPU in time proportional to the texels that move.
 * Each map keeps only its 8×8-texel tiles that hold a texel with A ≠ 0 inside its region, as
 * RGBA half floats (lossless for half packages; float packages round to half, far below the
 * bake error). An index lists, per output tile, the map tiles that land on it (map order),
 * so a thread composes one output tile in a small accumulator and writes it once: no
 * memset of the whole map, no atomics, the same bits on any thread count. The arithmetic
 * and its order are fl_compose_cpu's (E.rgb += a·(A·RGB) per map, in map order; no FMA). */
#include "fl_internal.h"
#include "fl_threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define FL_HAVE_X86 1
#endif

enum { T = 8, TT = T * T };   /* tile side and texels per tile */

typedef struct entry {
    int map;                  /* map index (its weight) */
    uint32_t block;           /* index of the map's tile in `blocks` (TT × RGBA half) */
    uint64_t cover;           /* bit i: texel i of the tile has A > 0 (E.a) */
} entry;

struct fl_sparse_maps {
    int w, h, n, tx, ty;      /* map size, map count, tiles across and down */
    int tiles;                /* output tiles some map touches (in `tile`) */
    int *tile;                /* their indices (ty·tx order) */
    int *first;               /* tiles + 1: entries of tile k are first[k]..first[k+1]−1 */
    entry *entries;
    uint16_t *blocks;         /* TT × 4 halves per stored map tile */
    size_t block_count, entry_count;
};

/* IEEE binary16 <-> binary32 (round to nearest even; half packages convert exactly). */
static uint16_t to_half(float f)
{
    uint32_t x;
    memcpy(&x, &f, 4);
    uint32_t sign = (x >> 16) & 0x8000u, e = (x >> 23) & 0xffu, m = x & 0x7fffffu;
    if (e == 0xff) return (uint16_t)(sign | 0x7c00u | (m ? 0x200u : 0));
    int ex = (int)e - 127 + 15;
    if (ex >= 31) return (uint16_t)(sign | 0x7c00u);
    if (ex <= 0) {                       /* subnormal half (or zero) */
        if (ex < -10) return (uint16_t)sign;
        m |= 0x800000u;
        int shift = 14 - ex;
        uint32_t h = m >> shift, rem = m & ((1u << shift) - 1), half = 1u << (shift - 1);
        if (rem > half || (rem == half && (h & 1))) h++;
        return (uint16_t)(sign | h);
    }
    uint32_t h = ((uint32_t)ex << 10) | (m >> 13), rem = m & 0x1fffu;
    if (rem > 0x1000u || (rem == 0x1000u && (h & 1))) h++;   /* may carry into the exponent: right */
    return (uint16_t)(sign | h);
}

static float from_half(uint16_t h)
{
    uint32_t sign = (uint32_t)(h & 0x8000u) << 16, e = (h >> 10) & 0x1fu, m = h & 0x3ffu, x;
    if (e == 0) {
        if (!m) x = sign;
        else {                           /* subnormal: normalise */
            int s = 0;
            while (!(m & 0x400u)) m <<= 1, s++;
            x = sign | ((uint32_t)(113 - s) << 23) | ((m & 0x3ffu) << 13);
        }
    } else if (e == 31) x = sign | 0x7f800000u | (m << 13);
    else x = sign | ((e + 112) << 23) | (m << 13);
    float f;
    memcpy(&f, &x, 4);
    return f;
}

void fl_sparse_maps_free(fl_sparse_maps *s)
{
    if (!s) return;
    free(s->tile), free(s->first), free(s->entries), free(s->blocks);
    free(s);
}

fl_status fl_sparse_maps_build(int w, int h, int n, const float *const *maps, const int *regions, fl_sparse_maps **out)
{
    if (!out || w < 1 || h < 1 || n < 0 || (n > 0 && (!maps || !regions)))
        return fl_fail(FL_E_ARGUMENT, "fl_sparse_maps_build: bad arguments");
    *out = NULL;
    fl_sparse_maps *s = calloc(1, sizeof *s);
    if (!s) return fl_fail(FL_E_NOMEM, "fl_sparse_maps_build: out of memory");
    s->w = w, s->h = h, s->n = n, s->tx = (w + T - 1) / T, s->ty = (h + T - 1) / T;
    size_t ntiles = (size_t)s->tx * (size_t)s->ty;
    /* Pass 1: which (map, tile) pairs hold a texel with A ≠ 0 inside the map's region. */
    uint8_t *used = calloc(ntiles * (size_t)(n > 0 ? n : 1), 1);
    int *count = calloc(ntiles, sizeof *count);
    if (!used || !count) goto nomem;
    for (int i = 0; i < n; i++) {
        const int *r = regions + 4 * i;
        int x0 = r[0] < 0 ? 0 : r[0], y0 = r[1] < 0 ? 0 : r[1];
        int x1 = r[2] >= w ? w - 1 : r[2], y1 = r[3] >= h ? h - 1 : r[3];
        if (!maps[i]) continue;
        for (int y = y0; y <= y1; y++)
            for (int x = x0; x <= x1; x++)
                if (maps[i][((size_t)y * (size_t)w + (size_t)x) * 4 + 3] != 0.0f) {
                    size_t t = (size_t)(y / T) * (size_t)s->tx + (size_t)(x / T);
                    if (!used[t * (size_t)n + (size_t)i]) used[t * (size_t)n + (size_t)i] = 1, count[t]++, s->entry_count++;
                }
    }
    for (size_t t = 0; t < ntiles; t++) s->tiles += count[t] > 0;
    s->tile = malloc(sizeof(int) * ((size_t)s->tiles + 1));
    s->first = malloc(sizeof(int) * ((size_t)s->tiles + 1));
    s->entries = malloc(sizeof(entry) * (s->entry_count + 1));
    s->blocks = calloc((s->entry_count + 1) * TT * 4, sizeof(uint16_t));
    if (!s->tile || !s->first || !s->entries || !s->blocks) goto nomem;
    /* Pass 2: copy each used tile (region-clipped, zeros elsewhere) as halves. */
    size_t e = 0;
    int k = 0;
    for (size_t t = 0; t < ntiles; t++) {
        if (!count[t]) continue;
        s->tile[k] = (int)t, s->first[k] = (int)e, k++;
        int bx = (int)(t % (size_t)s->tx) * T, by = (int)(t / (size_t)s->tx) * T;
        for (int i = 0; i < n; i++) {
            if (!used[t * (size_t)n + (size_t)i]) continue;
            const int *r = regions + 4 * i;
            entry *en = &s->entries[e];
            en->map = i, en->block = (uint32_t)e, en->cover = 0;
            uint16_t *b = s->blocks + e * TT * 4;
            for (int j = 0; j < TT; j++) {
                int x = bx + j % T, y = by + j / T;
                if (x >= w || y >= h || x < r[0] || x > r[2] || y < r[1] || y > r[3]) continue;
                const float *p = maps[i] + ((size_t)y * (size_t)w + (size_t)x) * 4;
                for (int c = 0; c < 4; c++) b[4 * j + c] = to_half(p[c]);
                if (p[3] > 0.0f) en->cover |= UINT64_C(1) << j;
            }
            e++;
        }
    }
    s->first[k] = (int)e;
    s->block_count = e;
    free(used), free(count);
    *out = s;
    return FL_OK;
nomem:
    free(used), free(count);
    fl_sparse_maps_free(s);
    return fl_fail(FL_E_NOMEM, "fl_sparse_maps_build: out of memory (%d maps of %dx%d)", n, w, h);
}

size_t fl_sparse_maps_bytes(const fl_sparse_maps *s)
{
    if (!s) return 0;
    return sizeof *s + s->block_count * TT * 4 * sizeof(uint16_t) + (s->entry_count + 1) * sizeof(entry) +
           2 * ((size_t)s->tiles + 1) * sizeof(int);
}

void fl_sparse_maps_counts(const fl_sparse_maps *s, size_t *map_tiles, size_t *tiles)
{
    if (map_tiles) *map_tiles = s ? s->block_count : 0;
    if (tiles) *tiles = s ? (size_t)s->tiles : 0;
}

/* acc[4·TT] += a·(A·RGBA) over one tile (acc's A lane is junk, E.a comes from the cover bits). */
static void add_tile_c(float *acc, const uint16_t *b, float a)
{
    for (int j = 0; j < TT; j++, b += 4, acc += 4) {
        float A = from_half(b[3]);
        acc[0] += a * (A * from_half(b[0]));
        acc[1] += a * (A * from_half(b[1]));
        acc[2] += a * (A * from_half(b[2]));
    }
}

#ifdef FL_HAVE_X86
/* Two texels per 256-bit step; the same operations as add_tile_c (mul, mul, add: no FMA). */
__attribute__((target("avx,f16c"))) static void add_tile_f16c(float *acc, const uint16_t *b, float a)
{
    __m256 va = _mm256_set1_ps(a);
    for (int j = 0; j < TT; j += 2, b += 8, acc += 8) {
        __m256 v = _mm256_cvtph_ps(_mm_loadu_si128((const __m128i *)b));
        __m256 A = _mm256_permute_ps(v, 0xff);
        _mm256_storeu_ps(acc, _mm256_add_ps(_mm256_loadu_ps(acc), _mm256_mul_ps(va, _mm256_mul_ps(A, v))));
    }
}

/* Four texels per 512-bit step: the same operations again. */
__attribute__((target("avx512f"))) static void add_tile_avx512(float *acc, const uint16_t *b, float a)
{
    __m512 va = _mm512_set1_ps(a);
    for (int j = 0; j < TT; j += 4, b += 16, acc += 16) {
        __m512 v = _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)b));
        __m512 A = _mm512_permute_ps(v, 0xff);
        _mm512_storeu_ps(acc, _mm512_add_ps(_mm512_loadu_ps(acc), _mm512_mul_ps(va, _mm512_mul_ps(A, v))));
    }
}
#endif

typedef void (*add_tile_fn)(float *, const uint16_t *, float);

static add_tile_fn pick_kernel(void)
{
#ifdef FL_HAVE_X86
    static int have = -1;
    if (have < 0) {
        __builtin_cpu_init();
        /* every AVX2 CPU has F16C (clang's builtin does not name "f16c") */
        have = __builtin_cpu_supports("avx512f") ? 2 : __builtin_cpu_supports("avx2") ? 1 : 0;
    }
    if (have == 2) return add_tile_avx512;
    if (have) return add_tile_f16c;
#endif
    return add_tile_c;
}

typedef struct job { const fl_sparse_maps *s; const float *weights; float *out; add_tile_fn add; } job;

static void compose_tiles(void *ctx, int k0, int k1)
{
    const job *jb = ctx;
    const fl_sparse_maps *s = jb->s;
    float acc[4 * TT] __attribute__((aligned(32)));
    for (int k = k0; k < k1; k++) {
        memset(acc, 0, sizeof acc);
        uint64_t cover = 0;
        for (int e = s->first[k]; e < s->first[k + 1]; e++) {
            const entry *en = &s->entries[e];
            float a = jb->weights[en->map];
            if (a == 0.0f) continue;    /* fl_compose_cpu skips these maps: their A does not count */
            jb->add(acc, s->blocks + (size_t)en->block * TT * 4, a);
            cover |= en->cover;
        }
        int t = s->tile[k], bx = (t % s->tx) * T, by = (t / s->tx) * T;
        int nx = s->w - bx < T ? s->w - bx : T, ny = s->h - by < T ? s->h - by : T;
        for (int y = 0; y < ny; y++) {
            float *d = jb->out + ((size_t)(by + y) * (size_t)s->w + (size_t)bx) * 4;
            const float *a = acc + 4 * T * y;
            for (int x = 0; x < nx; x++, d += 4, a += 4) {
                d[0] = a[0], d[1] = a[1], d[2] = a[2];
                d[3] = (cover >> (y * T + x)) & 1 ? 1.0f : 0.0f;
            }
        }
    }
}

void fl_compose_sparse(const fl_sparse_maps *s, const float *weights, fl_threads *threads, float *out_rgba)
{
    if (!s || !weights || !out_rgba) return;
    job jb = {s, weights, out_rgba, pick_kernel()};
    fl_threads_run(threads, s->tiles, 16, compose_tiles, &jb);
}

typedef struct interp_job { const fl_sparse_maps *s; const float *const *keys; const float *c; float *out; } interp_job;

static void interp_tiles(void *ctx, int k0, int k1)
{
    const interp_job *jb = ctx;
    const fl_sparse_maps *s = jb->s;
    for (int k = k0; k < k1; k++) {
        int t = s->tile[k], bx = (t % s->tx) * T, by = (t / s->tx) * T;
        int nx = s->w - bx < T ? s->w - bx : T, ny = s->h - by < T ? s->h - by : T;
        for (int y = 0; y < ny; y++) {
            size_t off = ((size_t)(by + y) * (size_t)s->w + (size_t)bx) * 4;
            const float *const k4[4] = {jb->keys[0] + off, jb->keys[1] + off, jb->keys[2] + off, jb->keys[3] + off};
            fl_interp_cpu((size_t)nx, k4, jb->c, jb->out + off);
        }
    }
}

void fl_interp_sparse(const fl_sparse_maps *s, const float *const keys[4], const float c[4], fl_threads *t, float *out)
{
    if (!s || !keys || !c || !out) return;
    interp_job jb = {s, keys, c, out};
    fl_threads_run(t, s->tiles, 16, interp_tiles, &jb);
}
