/* fl_compose_sparse.c: stage 1 on the CPU in time proportional to the texels that move.
 * Composition reads every stored texel of every map each frame, so its cost is the bytes it
 * reads (issue 7: ~7.7 GB/s for one core here). Each map therefore keeps, per 8×8-texel tile
 * of the output, only the texels with A ≠ 0 inside its region, packed (a 64-bit mask says
 * which), as half floats, and only R, G, B: the bake writes A = 0 or 1, and A·RGB = RGB
 * exactly where A = 1, so A is stored only for a tile where some A is neither (flagged).
 * Half floats are lossless for half packages (float packages round to half, far below the
 * bake error). An index lists, per output tile, the map tiles that land on it (map order),
 * so a thread composes one output tile in an accumulator held in registers and writes it
 * once: no memset of the whole map, no atomics, the same bits on any thread count. The
 * arithmetic and its order are fl_compose_cpu's (E.rgb += a·(A·RGB) per map, in map order;
 * no FMA), so the result is bit-equal to it. */
#define _DEFAULT_SOURCE /* madvise */
#include "fl_internal.h"
#include "fl_threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#if defined(__linux__)
#include <sys/mman.h>
#endif
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define FL_HAVE_X86 1
#endif

enum { T = 8, TT = T * T, CH = 16 };   /* tile side, texels per tile, texels per chunk (one 512-bit vector) */
#define HAS_A 0x80000000u                 /* entry's map word: this tile stores A too (quantised: its A > 0 mask) */
#define Q16 0x40000000u                   /* quantised entry's map word: 16-bit steps (8-bit would miss the tolerance) */
#define QZERO 0x20000000u                 /* quantised entry's map word: |A·RGB| ≤ the tolerance: no values, 0 */
#define MAPF_INDEX(f) ((f) & ~(HAS_A | Q16 | QZERO))
#define QHEAD 12                          /* bytes of a quantised entry's steps and low ends (6 halves) */
#define PAD 64                            /* halves after the data: a chunk's vector load may read past its texels */
#define AHEAD 2048                        /* bytes the AVX-512 kernels prefetch ahead of what they read */
#define AHEAD_LINES 6                     /* lines the halves kernel prefetches per entry: 64 texels' R, G, B */

struct fl_sparse_maps {
    int w, h, n, tx, ty;      /* map size, map count, tiles across and down */
    int tiles;                /* output tiles some map touches (in `tile`) */
    int *tile;                /* their indices (ty·tx order) */
    int *first;               /* tiles + 1: entries of tile k are first[k]..first[k+1]−1 */
    size_t *data_at;          /* tiles: where tile k's entries' texels start in `data` */
    uint64_t *nz;             /* per entry: bit i = texel i of the tile has A ≠ 0 (stored) */
    uint32_t *mapf;           /* per entry: map index (its weight) | HAS_A */
    uint16_t *data;           /* per entry: its stored texels' R, then G, then B (then A, after a leading
                                 64-bit A > 0 mask, for HAS_A entries), each in texel order */
    size_t entry_count, data_count;
    /* quantised layout (fl_sparse_maps_build_quantised; data_at then counts bytes of `data`):
     * per entry 6 halves (step s and low end lo of R, G, B: the stored value is lo + s·q), the
     * A > 0 mask where it is not nz (HAS_A), then per chunk the texels' q for R, G, B as bytes
     * (Q16 entries: 16-bit). A·RGB is stored premultiplied: no A. A QZERO entry, whose every
     * |A·RGB| is within the tolerance of 0, keeps only its A > 0 mask (if HAS_A). */
    int quantised;
    float *err;               /* per map: the worst |stored − A·RGB| over its texels and channels */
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

/* The stored texels, zeroed. Composition reads them all every frame, in order: on 2 MB pages
 * (Linux transparent huge pages, asked for where the system leaves it to the program) a read
 * of them needs 1/512 the page walks, and the frame's other stages evict the TLB (one core, 26 MB
 * read alone: ~0.9× the time; ICT 512² compose ~0.98×). Advice only: else it is plain memory. */
static void *data_alloc(size_t bytes)
{
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    const size_t huge = (size_t)2 << 20;
    void *p = NULL;
    if (bytes >= huge && !posix_memalign(&p, huge, bytes)) {
        madvise(p, bytes / huge * huge, MADV_HUGEPAGE);   /* before the first touch; the tail stays in small pages */
        return memset(p, 0, bytes);
    }
#endif
    return calloc(bytes, 1);
}

void fl_sparse_maps_free(fl_sparse_maps *s)
{
    if (!s) return;
    free(s->tile), free(s->first), free(s->data_at), free(s->nz), free(s->mapf), free(s->data), free(s->err);
    free(s);
}

/* halves an entry stores */
static size_t entry_halves(uint64_t nz, uint32_t mapf)
{
    size_t k = (size_t)__builtin_popcountll(nz);
    return mapf & HAS_A ? 4 + 4 * k : 3 * k;
}

/* chunks of 16 texels that hold a stored texel */
static inline int chunks_used(uint64_t nz)
{
    return ((nz & 0xffffu) != 0) + ((nz >> 16 & 0xffffu) != 0) + ((nz >> 32 & 0xffffu) != 0) + ((nz >> 48) != 0);
}

/* bytes a quantised entry stores */
static size_t entry_bytes(uint64_t nz, uint32_t mapf)
{
    size_t k = (size_t)__builtin_popcountll(nz), mask = mapf & HAS_A ? 8 : 0;
    (void)k;
    return mapf & QZERO ? mask : QHEAD + mask + (size_t)chunks_used(nz) * 3 * CH * (mapf & Q16 ? 2 : 1);
}

/* the half at or below x (at or above: half_up), so that a range rounded to halves still holds x */
static uint16_t half_down(float x)
{
    uint16_t h = to_half(x);
    if (from_half(h) <= x) return h;
    return h & 0x8000u ? (uint16_t)(h + 1) : h == 0 ? (uint16_t)0x8001u : (uint16_t)(h - 1);
}
static uint16_t half_up(float x) { return (uint16_t)(half_down(-x) ^ 0x8000u); }

/* One map tile quantised: per channel the stored texels' A·RGB (v[j][c], j a set bit of nz)
 * as lo + s·q, q < 2^bits, s and lo halves (head: s R, G, B, then lo). With q non-NULL, writes
 * the q of each used chunk in full (16 R's, 16 G's, 16 B's; 0 at the texels not stored), so
 * that the kernel needs no expand. Returns the worst |lo + s·q − v|. */
static float quantise_entry(const float (*v)[3], uint64_t nz, int bits, uint16_t head[6], uint8_t *q)
{
    float top = (float)((1 << bits) - 1), worst = 0.0f, st[3], lo[3];
    for (int c = 0; c < 3; c++) {
        float l = INFINITY, hi = -INFINITY;
        for (int j = 0; j < TT; j++)
            if (nz >> j & 1) l = v[j][c] < l ? v[j][c] : l, hi = v[j][c] > hi ? v[j][c] : hi;
        head[3 + c] = half_down(l), lo[c] = from_half(head[3 + c]);
        head[c] = half_up((hi - lo[c]) / top), st[c] = from_half(head[c]);
    }
    for (int ch = 0; ch < TT / CH; ch++) {
        if (!(nz >> (CH * ch) & 0xffffu)) continue;
        for (int c = 0; c < 3; c++)
            for (int i = 0; i < CH; i++) {
                int j = CH * ch + i;
                long n = 0;
                if (nz >> j & 1) {
                    const float x = v[j][c];
                    n = st[c] > 0.0f ? lrintf((x - lo[c]) / st[c]) : 0;
                    n = n < 0 ? 0 : n > (long)top ? (long)top : n;
                    float e = fabsf(st[c] * (float)n + lo[c] - x);
                    worst = e > worst ? e : worst;
                }
                if (q && bits == 8) q[c * CH + i] = (uint8_t)n;
                if (q && bits == 16) {
                    uint16_t n16 = (uint16_t)n;
                    memcpy(q + 2 * (c * CH + i), &n16, 2);
                }
            }
        if (q) q += 3 * CH * (bits / 8);
    }
    return worst;
}

static fl_status build(int w, int h, int n, const float *const *maps, const int *regions, const float *tolerance,
                       fl_sparse_maps **out)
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
    s->quantised = tolerance != NULL;
    s->err = calloc((size_t)(n > 0 ? n : 1), sizeof(float));
    if (!used || !count || !s->err) goto nomem;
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
    s->data_at = malloc(sizeof(size_t) * ((size_t)s->tiles + 1));
    s->nz = malloc(sizeof(uint64_t) * (s->entry_count + 1));
    s->mapf = malloc(sizeof(uint32_t) * (s->entry_count + 1));
    if (!s->tile || !s->first || !s->data_at || !s->nz || !s->mapf) goto nomem;
    /* Pass 2: each entry's stored texels (A ≠ 0, region-clipped) and whether it needs A. */
    for (int pass = 0; pass < 2; pass++) {
        size_t e = 0, d = 0;
        int k = 0;
        for (size_t t = 0; t < ntiles; t++) {
            if (!count[t]) continue;
            s->tile[k] = (int)t, s->first[k] = (int)e, s->data_at[k] = d, k++;
            int bx = (int)(t % (size_t)s->tx) * T, by = (int)(t / (size_t)s->tx) * T;
            /* quantised: a tile's 8-bit entries first, then its 16-bit ones, then its QZERO ones
             * (used[] = 1 + that class, once known), so that the kernel's branches predict */
            for (int cls = 0, i = 0; cls < (s->quantised ? 3 : 1); i + 1 < n ? i++ : (i = 0, cls++)) {
                uint8_t *u = used + t * (size_t)n + (size_t)i;
                if (!*u || (*u > 1 && *u - 2 != cls)) continue;
                const int *r = regions + 4 * i;
                uint64_t nz = 0, cover = 0;
                uint32_t mapf = (uint32_t)i;
                const float *px[TT] = {0};
                for (int j = 0; j < TT; j++) {
                    int x = bx + j % T, y = by + j / T;
                    if (x >= w || y >= h || x < r[0] || x > r[2] || y < r[1] || y > r[3]) continue;
                    const float *p = maps[i] + ((size_t)y * (size_t)w + (size_t)x) * 4;
                    if (p[3] == 0.0f) continue;
                    px[j] = p, nz |= UINT64_C(1) << j;
                    if (p[3] > 0.0f) cover |= UINT64_C(1) << j;
                    if (p[3] != 1.0f) mapf |= HAS_A;
                }
                if (s->quantised) {   /* A·RGB as 8-bit steps of the tile's range, 16-bit where that misses the tolerance */
                    float v[TT][3] = {{0}}, most = 0.0f;
                    uint16_t head[6];
                    for (int j = 0; j < TT; j++)
                        if (px[j])
                            for (int c = 0; c < 3; c++) {
                                v[j][c] = px[j][3] * px[j][c];   /* as fl_compose_cpu's A·RGB */
                                most = fabsf(v[j][c]) > most ? fabsf(v[j][c]) : most;
                            }
                    uint8_t *b = pass ? (uint8_t *)s->data + d : NULL;
                    mapf = (mapf & ~HAS_A) | (cover != nz ? HAS_A : 0);
                    float qe = most;
                    if (most > tolerance[i]) {   /* else: all 0 (QZERO), within the tolerance */
                        qe = quantise_entry((const float (*)[3])v, nz, 8, head, NULL);
                        if (qe > tolerance[i]) mapf |= Q16, qe = quantise_entry((const float (*)[3])v, nz, 16, head, NULL);
                    } else mapf |= QZERO;
                    int kind = mapf & QZERO ? 2 : mapf & Q16 ? 1 : 0;
                    *u = (uint8_t)(2 + kind);
                    if (kind != cls) continue;   /* emitted with its class */
                    if (b && !(mapf & QZERO)) memcpy(b, head, QHEAD), b += QHEAD;
                    if (b && (mapf & HAS_A)) memcpy(b, &cover, 8), b += 8;
                    if (b && !(mapf & QZERO)) quantise_entry((const float (*)[3])v, nz, mapf & Q16 ? 16 : 8, head, b);
                    if (qe > s->err[i]) s->err[i] = qe;
                    s->nz[e] = nz, s->mapf[e] = mapf;
                    d += entry_bytes(nz, mapf), e++;
                    continue;
                }
                if (pass) {   /* channel-major over the whole tile: a chunk's R, G, B sit at one offset of 3 runs */
                    uint16_t *b = s->data + d;
                    if (mapf & HAS_A) memcpy(b, &cover, 8), b += 4;
                    int m = (int)__builtin_popcountll(nz), q = 0;
                    for (int j = 0; j < TT; j++) {
                        if (!px[j]) continue;
                        for (int ch = 0; ch < (mapf & HAS_A ? 4 : 3); ch++) b[ch * m + q] = to_half(px[j][ch]);
                        q++;
                    }
                }
                s->nz[e] = nz, s->mapf[e] = mapf;
                d += entry_halves(nz, mapf), e++;
            }
        }
        s->first[k] = (int)e, s->data_at[k] = d;
        if (!pass) {
            s->data_count = d;
            s->data = data_alloc(((s->quantised ? d / 2 + 1 : d) + PAD) * sizeof(uint16_t));
            if (!s->data) goto nomem;
        }
    }
    free(used), free(count);
    *out = s;
    return FL_OK;
nomem:
    free(used), free(count);
    fl_sparse_maps_free(s);
    return fl_fail(FL_E_NOMEM, "fl_sparse_maps_build: out of memory (%d maps of %dx%d)", n, w, h);
}

fl_status fl_sparse_maps_build(int w, int h, int n, const float *const *maps, const int *regions, fl_sparse_maps **out)
{
    return build(w, h, n, maps, regions, NULL, out);
}

fl_status fl_sparse_maps_build_quantised(int w, int h, int n, const float *const *maps, const int *regions,
                                         const float *tolerance, fl_sparse_maps **out)
{
    if (n > 0 && !tolerance) return fl_fail(FL_E_ARGUMENT, "fl_sparse_maps_build_quantised: no tolerances");
    for (int i = 0; i < n; i++)
        if (!(tolerance[i] >= 0.0f))
            return fl_fail(FL_E_ARGUMENT, "fl_sparse_maps_build_quantised: map %d: tolerance %g (must be >= 0)", i, (double)tolerance[i]);
    static const float none = 0.0f;
    return build(w, h, n, maps, regions, n > 0 ? tolerance : &none, out);
}

fl_status fl_sparse_maps_for_face(const fl_package *pkg, int w, int h, int n, const float *const *maps, const int *regions,
                                  int quantised, fl_sparse_maps **out)
{
    if (!quantised || n < 1 || !fl_compose_quantised_fast()) return fl_sparse_maps_build(w, h, n, maps, regions, out);
    float *tol = malloc(sizeof(float) * (size_t)n);
    if (!tol) return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory");
    for (int i = 0; i < n; i++) {
        fl_map_info info;
        tol[i] = fl_package_map_info(pkg, i, &info) ? 0.0f : FL_COMPOSE_TOLERANCE * info.max_displacement;
    }
    fl_status st = fl_sparse_maps_build_quantised(w, h, n, maps, regions, tol, out);
    free(tol);
    return st;
}

float fl_sparse_maps_error(const fl_sparse_maps *s, int map)
{
    return s && map >= 0 && map < s->n ? s->err[map] : 0.0f;
}

size_t fl_sparse_maps_bytes(const fl_sparse_maps *s)
{
    if (!s) return 0;
    size_t data = s->quantised ? s->data_count / 2 + 1 : s->data_count;
    return sizeof *s + (data + PAD) * sizeof(uint16_t) + (s->entry_count + 1) * (sizeof(uint64_t) + sizeof(uint32_t)) +
           ((size_t)s->tiles + 1) * (2 * sizeof(int) + sizeof(size_t)) + (size_t)(s->n > 0 ? s->n : 1) * sizeof(float);
}

void fl_sparse_maps_counts(const fl_sparse_maps *s, size_t *map_tiles, size_t *tiles)
{
    if (map_tiles) *map_tiles = s ? s->entry_count : 0;
    if (tiles) *tiles = s ? (size_t)s->tiles : 0;
}

/* Where output tile k goes: E's texels (bx, by)…(bx + nx − 1, by + ny − 1). */
static void tile_box(const fl_sparse_maps *s, int k, int *bx, int *by, int *nx, int *ny)
{
    int t = s->tile[k];
    *bx = (t % s->tx) * T, *by = (t / s->tx) * T;
    *nx = s->w - *bx < T ? s->w - *bx : T, *ny = s->h - *by < T ? s->h - *by : T;
}

/* E's texels of one tile from the accumulator (acc[c][j]: channel c of texel j) and the A > 0 mask */
static void write_tile(const fl_sparse_maps *s, int k, float acc[3][TT], uint64_t cover, float *out)
{
    int bx, by, nx, ny;
    tile_box(s, k, &bx, &by, &nx, &ny);
    for (int y = 0; y < ny; y++) {
        float *d = out + ((size_t)(by + y) * (size_t)s->w + (size_t)bx) * 4;
        for (int x = 0; x < nx; x++, d += 4) {
            int j = y * T + x;
            d[0] = acc[0][j], d[1] = acc[1][j], d[2] = acc[2][j];
            d[3] = (cover >> j) & 1 ? 1.0f : 0.0f;
        }
    }
}

/* Entry e of a tile: its weight, or 0 with p moved past its texels (fl_compose_cpu skips a map
 * of weight 0: its A does not count). Else *nz is its stored texels, its A > 0 mask joins *cov
 * and p moves past that mask of a HAS_A entry. */
static inline float entry_begin(const fl_sparse_maps *s, int e, const float *weights, const uint16_t **p, int *alpha,
                                uint64_t *nz, uint64_t *cov)
{
    uint32_t mapf = s->mapf[e];
    float a = weights[mapf & ~HAS_A];
    *nz = s->nz[e];
    if (a == 0.0f) {
        *p += entry_halves(*nz, mapf);
        return 0.0f;
    }
    *alpha = (mapf & HAS_A) != 0;
    uint64_t cover = *nz;
    if (*alpha) memcpy(&cover, *p, 8), *p += 4;
    *cov |= cover;
    return a;
}

/* Plain C: every stored texel, fl_compose_cpu's operations. */
static void compose_tile_c(const fl_sparse_maps *s, const float *weights, int k, float *out)
{
    float acc[3][TT];
    memset(acc, 0, sizeof acc);
    uint64_t cov = 0;
    const uint16_t *p = s->data + s->data_at[k];
    for (int e = s->first[k]; e < s->first[k + 1]; e++) {
        int alpha = 0;
        uint64_t nz;
        float a = entry_begin(s, e, weights, &p, &alpha, &nz, &cov);
        if (a == 0.0f) continue;
        int cnt = __builtin_popcountll(nz), q = 0;
        for (uint64_t m = nz; m; q++, m &= m - 1) {
            int j = __builtin_ctzll(m);
            float A = alpha ? from_half(p[3 * cnt + q]) : 1.0f;
            for (int ch = 0; ch < 3; ch++) acc[ch][j] += a * (A * from_half(p[ch * cnt + q]));
        }
        p += (alpha ? 4 : 3) * cnt;
    }
    write_tile(s, k, acc, cov, out);
}

/* Quantised entry e: its weight, else 0 (weight 0, or a QZERO entry: nothing to add) with p
 * moved past it; its steps and low ends times the weight (as[3], ao[3]); its A > 0 mask joined
 * to *cov (where the weight is not 0: fl_compose_cpu's A); p at its first chunk. */
static inline float qentry_begin(const fl_sparse_maps *s, int e, const float *weights, const uint8_t **p,
                                 const uint8_t **head, uint64_t *cov)
{
    uint32_t mapf = s->mapf[e];
    float a = weights[MAPF_INDEX(mapf)];
    if (a == 0.0f) {
        *p += entry_bytes(s->nz[e], mapf);
        return 0.0f;
    }
    *head = *p;
    if (!(mapf & QZERO)) *p += QHEAD;
    uint64_t cover = s->nz[e];
    if (mapf & HAS_A) memcpy(&cover, *p, 8), *p += 8;
    *cov |= cover;
    return mapf & QZERO ? 0.0f : a;
}

/* Plain C, quantised layout: E.rgb += (a·s)·q + a·lo per stored texel, in map order. */
static void compose_tile_q_c(const fl_sparse_maps *s, const float *weights, int k, float *out)
{
    float acc[3][TT];
    memset(acc, 0, sizeof acc);
    uint64_t cov = 0;
    const uint8_t *p = (const uint8_t *)s->data + s->data_at[k];
    for (int e = s->first[k]; e < s->first[k + 1]; e++) {
        const uint8_t *hp;
        float a = qentry_begin(s, e, weights, &p, &hp, &cov), as[3], ao[3];
        if (a == 0.0f) continue;
        uint16_t head[6];
        memcpy(head, hp, QHEAD);
        for (int c = 0; c < 3; c++) as[c] = a * from_half(head[c]), ao[c] = a * from_half(head[3 + c]);
        int wide = (s->mapf[e] & Q16) != 0;
        uint64_t nz = s->nz[e];
        for (int c = 0; c < TT / CH; c++) {
            unsigned m = (unsigned)(nz >> (CH * c)) & 0xffffu;
            if (!m) continue;
            for (; m; m &= m - 1) {
                int i = __builtin_ctz(m);
                for (int ch = 0; ch < 3; ch++) {
                    unsigned v = p[ch * CH + i];
                    if (wide) {
                        uint16_t v16;
                        memcpy(&v16, p + 2 * (ch * CH + i), 2);
                        v = v16;
                    }
                    acc[ch][CH * c + i] += as[ch] * (float)v + ao[ch];
                }
            }
            p += 3 * CH * (wide ? 2 : 1);
        }
    }
    write_tile(s, k, acc, cov, out);
}

#ifdef FL_HAVE_X86
/* AVX-512: the tile's accumulator is 12 registers (3 channels × 4 chunks of 16 texels); a
 * chunk's packed texels are converted 16 at a time and expanded to their lanes by the mask. */
#define AVX512 __attribute__((target("avx512f"), always_inline)) static inline

AVX512 __m512 load_chunk(const uint16_t *p, __mmask16 m)
{
    return _mm512_maskz_expand_ps(m, _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)p)));
}

/* two rows of E (one chunk: texels 0–7 and 8–15) from the accumulator, RGBA interleaved by two-source permutes */
AVX512 void store_chunk_rows(float *row0, float *row1, __m512 r, __m512 g, __m512 b, __m512 A)
{
    const __m512i lo = _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
    const __m512i hi = _mm512_set_epi32(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8);
    const __m512i q0 = _mm512_set_epi32(23, 22, 7, 6, 21, 20, 5, 4, 19, 18, 3, 2, 17, 16, 1, 0);
    const __m512i q1 = _mm512_set_epi32(31, 30, 15, 14, 29, 28, 13, 12, 27, 26, 11, 10, 25, 24, 9, 8);
    __m512 rg0 = _mm512_permutex2var_ps(r, lo, g), rg1 = _mm512_permutex2var_ps(r, hi, g);   /* r0 g0 r1 g1 … */
    __m512 ba0 = _mm512_permutex2var_ps(b, lo, A), ba1 = _mm512_permutex2var_ps(b, hi, A);
    _mm512_storeu_ps(row0, _mm512_permutex2var_ps(rg0, q0, ba0));        /* texels 0–3 */
    _mm512_storeu_ps(row0 + 16, _mm512_permutex2var_ps(rg0, q1, ba0));   /* 4–7 */
    _mm512_storeu_ps(row1, _mm512_permutex2var_ps(rg1, q0, ba1));        /* 8–11: the next row */
    _mm512_storeu_ps(row1 + 16, _mm512_permutex2var_ps(rg1, q1, ba1));
}

/* one chunk of one entry: acc (3 channels) += a·(A·RGB) over the chunk's stored texels, which
 * sit at `at` in the entry's R, G, B (and A) runs (rgb: their starts; m: the chunk's mask). */
AVX512 void add_chunk(const uint16_t *const rgb[4], int at, __mmask16 m, __m512 va, int alpha, __m512 *r, __m512 *g, __m512 *b)
{
    __m512 R = load_chunk(rgb[0] + at, m), G = load_chunk(rgb[1] + at, m), B = load_chunk(rgb[2] + at, m);
    if (alpha) {
        __m512 A = load_chunk(rgb[3] + at, m);
        R = _mm512_mul_ps(A, R), G = _mm512_mul_ps(A, G), B = _mm512_mul_ps(A, B);
    }
    *r = _mm512_mask_add_ps(*r, m, *r, _mm512_mul_ps(va, R));
    *g = _mm512_mask_add_ps(*g, m, *g, _mm512_mul_ps(va, G));
    *b = _mm512_mask_add_ps(*b, m, *b, _mm512_mul_ps(va, B));
}

/* chunk c's mask (16 bits of nz) into a k register straight from memory: a kmov from a general
 * register takes port 5, which the expands and conversions fill (gcc turns _load_mask16 into one) */
AVX512 __mmask16 chunk_mask(const uint64_t *nz, int c)
{
    __mmask16 k;
    __asm__("kmovw %1, %0" : "=k"(k) : "m"(((const uint16_t *)nz)[c]));
    return k;
}

/* E's texels of a tile from the 12-register accumulator */
AVX512 void store_tile(const fl_sparse_maps *s, int k, __m512 acc[3][TT / CH], uint64_t cov, float *out)
{
    int bx, by, nx, ny;
    tile_box(s, k, &bx, &by, &nx, &ny);
    if (nx < T || ny < T) {   /* a map edge cuts the tile */
        float a[3][TT] __attribute__((aligned(64)));
        for (int c = 0; c < TT / CH; c++)
            for (int ch = 0; ch < 3; ch++) _mm512_store_ps(a[ch] + CH * c, acc[ch][c]);
        write_tile(s, k, a, cov, out);
        return;
    }
    for (int c = 0; c < TT / CH; c++) {
        float *row0 = out + ((size_t)(by + 2 * c) * (size_t)s->w + (size_t)bx) * 4;
        __m512 A = _mm512_maskz_mov_ps((__mmask16)(cov >> (CH * c)), _mm512_set1_ps(1.0f));
        store_chunk_rows(row0, row0 + (size_t)s->w * 4, acc[0][c], acc[1][c], acc[2][c], A);
    }
}

/* One entry's 4 chunks (alpha: a constant, so that each case is its own straight code) */
#define ADD_ENTRY(alpha)                                                                                 \
    do {                                                                                                 \
        add_chunk(rgb, 0, chunk_mask(nzp, 0), va, alpha, &r0, &g0, &b0);                                 \
        add_chunk(rgb, (int)_mm_popcnt_u64(nz << 48), chunk_mask(nzp, 1), va, alpha, &r1, &g1, &b1);     \
        add_chunk(rgb, (int)_mm_popcnt_u64(nz << 32), chunk_mask(nzp, 2), va, alpha, &r2, &g2, &b2);     \
        add_chunk(rgb, (int)_mm_popcnt_u64(nz << 16), chunk_mask(nzp, 3), va, alpha, &r3, &g3, &b3);     \
    } while (0)

/* a whole tile stored (ICT 256²: 28% of the map tiles, 512²: 45%): no expands, no masks */
AVX512 void add_full(const uint16_t *p, __m512 va, __m512 *r, __m512 *g, __m512 *b)
{
    *r = _mm512_add_ps(*r, _mm512_mul_ps(va, _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)p))));
    *g = _mm512_add_ps(*g, _mm512_mul_ps(va, _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)(p + TT)))));
    *b = _mm512_add_ps(*b, _mm512_mul_ps(va, _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)(p + 2 * TT)))));
}
#define ADD_FULL()                                                                                       \
    do {                                                                                                 \
        add_full(p, va, &r0, &g0, &b0), add_full(p + CH, va, &r1, &g1, &b1);                             \
        add_full(p + 2 * CH, va, &r2, &g2, &b2), add_full(p + 3 * CH, va, &r3, &g3, &b3);                \
    } while (0)

/* Composition reads its data once, in order, and waits on memory: the kernel holds too few
 * entries in flight for the hardware to fetch far enough ahead, so each entry asks for the
 * lines AHEAD bytes on, as many as the largest entry stores (ICT 256²/512², one core: ~0.75–0.9×
 * the time, session 7; a prefetch never faults, so the end of the data needs no care). Where
 * the data is in the caches, the cost is port 5 (the expands, 2 µops each on Skylake-SP, and
 * the conversions) and the instructions per chunk: an entry's R, G and B each in one run (a
 * chunk's at one offset: the stored texels before it), its masks loaded to k registers, whole
 * tiles without expands (ICT 256², data in L2: ~0.87× session 8's kernel; from DRAM ~0.95×, as
 * it then waits on the bytes: the data's and E's, read for ownership before it is written). */
__attribute__((target("avx512f,popcnt"))) static void compose_tile_avx512(const fl_sparse_maps *s, const float *weights,
                                                                          int k, float *out)
{
    /* the accumulator, named so that it stays in registers */
    __m512 r0 = _mm512_setzero_ps(), g0 = r0, b0 = r0, r1 = r0, g1 = r0, b1 = r0, r2 = r0, g2 = r0, b2 = r0, r3 = r0,
           g3 = r0, b3 = r0;
    uint64_t cov = 0;
    const uint16_t *p = s->data + s->data_at[k];
    for (int e = s->first[k]; e < s->first[k + 1]; e++) {
        int alpha = 0;   /* else A = 1 wherever stored: a·(1·RGB) = a·RGB */
        uint64_t nz;
        float a = entry_begin(s, e, weights, &p, &alpha, &nz, &cov);
        if (a == 0.0f) continue;
        int cnt = (int)_mm_popcnt_u64(nz);
        const uint64_t *nzp = s->nz + e;
        const uint16_t *const rgb[4] = {p, p + cnt, p + 2 * cnt, p + 3 * cnt};
        for (int l = 0; l < AHEAD_LINES; l++) _mm_prefetch((const char *)p + AHEAD + 64 * l, _MM_HINT_T0);
        __m512 va = _mm512_set1_ps(a);
        if (alpha) ADD_ENTRY(1);
        else if (nz == ~UINT64_C(0)) ADD_FULL();
        else ADD_ENTRY(0);
        p += (alpha ? 4 : 3) * cnt;
    }
    __m512 acc[3][TT / CH] = {{r0, r1, r2, r3}, {g0, g1, g2, g3}, {b0, b1, b2, b3}};
    store_tile(s, k, acc, cov, out);
}
#undef ADD_ENTRY
#undef ADD_FULL

/* Quantised layout: a chunk's q (16 bytes or 16 words, read past its texels: PAD) to floats */
AVX512 __m512 qload(const uint8_t *p, int wide)
{
    __m512i v = wide ? _mm512_cvtepu16_epi32(_mm256_loadu_si256((const __m256i *)p))
                     : _mm512_cvtepu8_epi32(_mm_loadu_si128((const __m128i *)p));
    return _mm512_cvtepi32_ps(v);
}

/* one chunk of one quantised entry: acc += a·(lo + s·q) at its stored texels (m); p moves past
 * the chunk if it is used (16 q per channel), and stays for an empty one (m = 0: nothing added) */
AVX512 const uint8_t *add_qchunk(const uint8_t *p, __mmask16 m, int wide, const __m512 vs[3], const __m512 vo[3], __m512 *r,
                                 __m512 *g, __m512 *b)
{
    const int step = CH << wide;
    _mm_prefetch((const char *)p + AHEAD, _MM_HINT_T0);   /* as add_chunk */
    *r = _mm512_mask_add_ps(*r, m, *r, _mm512_fmadd_ps(vs[0], qload(p, wide), vo[0]));
    *g = _mm512_mask_add_ps(*g, m, *g, _mm512_fmadd_ps(vs[1], qload(p + step, wide), vo[1]));
    *b = _mm512_mask_add_ps(*b, m, *b, _mm512_fmadd_ps(vs[2], qload(p + 2 * step, wide), vo[2]));
    return p + (m ? 3 * step : 0);
}

__attribute__((target("avx512f"))) static void compose_tile_q_avx512(const fl_sparse_maps *s, const float *weights, int k,
                                                                      float *out)
{
    __m512 r0 = _mm512_setzero_ps(), g0 = r0, b0 = r0, r1 = r0, g1 = r0, b1 = r0, r2 = r0, g2 = r0, b2 = r0, r3 = r0,
           g3 = r0, b3 = r0;
    uint64_t cov = 0;
    const uint8_t *p = (const uint8_t *)s->data + s->data_at[k];
    for (int e = s->first[k]; e < s->first[k + 1]; e++) {
        const uint8_t *hp;
        float a = qentry_begin(s, e, weights, &p, &hp, &cov);
        if (a == 0.0f) continue;
        /* steps and low ends (halves, read past: PAD) times the weight, each to every lane */
        __m512 hd = _mm512_mul_ps(_mm512_set1_ps(a), _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)hp)));
        const __m512 vs[3] = {_mm512_permutexvar_ps(_mm512_set1_epi32(0), hd), _mm512_permutexvar_ps(_mm512_set1_epi32(1), hd),
                              _mm512_permutexvar_ps(_mm512_set1_epi32(2), hd)};
        const __m512 vo[3] = {_mm512_permutexvar_ps(_mm512_set1_epi32(3), hd), _mm512_permutexvar_ps(_mm512_set1_epi32(4), hd),
                              _mm512_permutexvar_ps(_mm512_set1_epi32(5), hd)};
        uint64_t nz = s->nz[e];
        if (s->mapf[e] & Q16) {
            p = add_qchunk(p, (__mmask16)nz, 1, vs, vo, &r0, &g0, &b0);
            p = add_qchunk(p, (__mmask16)(nz >> 16), 1, vs, vo, &r1, &g1, &b1);
            p = add_qchunk(p, (__mmask16)(nz >> 32), 1, vs, vo, &r2, &g2, &b2);
            p = add_qchunk(p, (__mmask16)(nz >> 48), 1, vs, vo, &r3, &g3, &b3);
        } else {
            p = add_qchunk(p, (__mmask16)nz, 0, vs, vo, &r0, &g0, &b0);
            p = add_qchunk(p, (__mmask16)(nz >> 16), 0, vs, vo, &r1, &g1, &b1);
            p = add_qchunk(p, (__mmask16)(nz >> 32), 0, vs, vo, &r2, &g2, &b2);
            p = add_qchunk(p, (__mmask16)(nz >> 48), 0, vs, vo, &r3, &g3, &b3);
        }
    }
    __m512 acc[3][TT / CH] = {{r0, r1, r2, r3}, {g0, g1, g2, g3}, {b0, b1, b2, b3}};
    store_tile(s, k, acc, cov, out);
}

/* The AVX2 kernel's permutes, one table for every instance: for each 8-bit mask m, lane l's
 * index among m's set bits (popcount of the bits below it) and its lane mask (−1 where set). */
#define BITS8(x) (((x) & 1) + ((x) >> 1 & 1) + ((x) >> 2 & 1) + ((x) >> 3 & 1) + ((x) >> 4 & 1) + ((x) >> 5 & 1) + ((x) >> 6 & 1) + ((x) >> 7 & 1))
#define PC(m, l) BITS8((m) & ((1 << (l)) - 1))
#define ON(m, l) ((m) >> (l) & 1)
#define LANES(m, f) {f(m, 0), f(m, 1), f(m, 2), f(m, 3), f(m, 4), f(m, 5), f(m, 6), f(m, 7)}
#define IDX(m, l) (ON(m, l) ? PC(m, l) : 0)
#define MSK(m, l) (ON(m, l) ? -1 : 0)
#define ENTRY(m) {LANES(m, IDX), LANES(m, MSK)}
#define E4(m) ENTRY(m), ENTRY(m + 1), ENTRY(m + 2), ENTRY(m + 3)
#define E16(m) E4(m), E4(m + 4), E4(m + 8), E4(m + 12)
#define E64(m) E16(m), E16(m + 16), E16(m + 32), E16(m + 48)
static const int32_t expand_table[256][2][8] __attribute__((aligned(32))) = {E64(0), E64(64), E64(128), E64(192)};
#undef PC
#undef BITS8
#undef ON
#undef LANES
#undef IDX
#undef MSK
#undef ENTRY
#undef E4
#undef E16
#undef E64

/* AVX2 + F16C (no expand instruction): 8 texels per step, a packed run converted and moved to
 * its lanes by a permute from a table indexed by the 8-bit mask; the accumulator in memory. */
__attribute__((target("avx2,f16c"))) static inline __m256 load8(const uint16_t *p, unsigned m)
{
    return _mm256_permutevar8x32_ps(_mm256_cvtph_ps(_mm_loadu_si128((const __m128i *)p)),
                                    _mm256_load_si256((const __m256i *)expand_table[m][0]));
}

__attribute__((target("avx2,f16c"))) static void compose_tile_avx2(const fl_sparse_maps *s, const float *weights, int k,
                                                                  float *out)
{
    float acc[3][TT] __attribute__((aligned(32)));
    memset(acc, 0, sizeof acc);
    uint64_t cov = 0;
    const uint16_t *p = s->data + s->data_at[k];
    for (int e = s->first[k]; e < s->first[k + 1]; e++) {
        int alpha = 0;
        uint64_t nz;
        float a = entry_begin(s, e, weights, &p, &alpha, &nz, &cov);
        if (a == 0.0f) continue;
        __m256 va = _mm256_set1_ps(a);
        int cnt = __builtin_popcountll(nz), at = 0;   /* at: the stored texels before these 8 */
        for (int e8 = 0; e8 < TT / 8; e8++) {
            unsigned mh = (unsigned)(nz >> (8 * e8)) & 0xffu;
            if (!mh) continue;
            const uint16_t *q = p + at;
            __m256 on = _mm256_castsi256_ps(_mm256_load_si256((const __m256i *)expand_table[mh][1]));
            __m256 A = alpha ? load8(q + 3 * cnt, mh) : _mm256_setzero_ps();
            for (int ch = 0; ch < 3; ch++) {
                float *d = acc[ch] + 8 * e8;
                __m256 v = load8(q + ch * cnt, mh), o = _mm256_load_ps(d);
                if (alpha) v = _mm256_mul_ps(A, v);
                _mm256_store_ps(d, _mm256_blendv_ps(o, _mm256_add_ps(o, _mm256_mul_ps(va, v)), on));
            }
            at += __builtin_popcount(mh);
        }
        p += (alpha ? 4 : 3) * cnt;
    }
    write_tile(s, k, acc, cov, out);
}
#endif

typedef void (*compose_tile_fn)(const fl_sparse_maps *, const float *, int, float *);

/* kernel 0: plain C, 1: AVX2 + F16C, 2: AVX-512; NULL where the CPU lacks it (or, for the
 * quantised layout, where it has no such kernel: AVX2 has none) */
static int have_simd(void)
{
#ifdef FL_HAVE_X86
    static int have = -1;
    if (have < 0) {
        __builtin_cpu_init();
        /* every AVX2 CPU has F16C (clang's builtin does not name "f16c") */
        have = __builtin_cpu_supports("avx512f") ? 2 : __builtin_cpu_supports("avx2") ? 1 : 0;
    }
    return have;
#else
    return 0;
#endif
}

static compose_tile_fn kernel(const fl_sparse_maps *s, int which)
{
    if (which > have_simd()) return NULL;
    if (s->quantised) {
#ifdef FL_HAVE_X86
        if (which == 2) return compose_tile_q_avx512;
#endif
        return which == 0 ? compose_tile_q_c : NULL;
    }
#ifdef FL_HAVE_X86
    if (which == 2) return compose_tile_avx512;
    if (which == 1) return compose_tile_avx2;
#endif
    return compose_tile_c;
}

static compose_tile_fn pick_kernel(const fl_sparse_maps *s)
{
    compose_tile_fn f = kernel(s, 2);
    if (!f) f = kernel(s, 1);
    return f ? f : kernel(s, 0);
}

int fl_compose_quantised_fast(void)
{
    return have_simd() >= 2;
}

typedef struct job { const fl_sparse_maps *s; const float *weights; float *out; compose_tile_fn tile; } job;

static void compose_tiles(void *ctx, int k0, int k1)
{
    const job *jb = ctx;
    for (int k = k0; k < k1; k++) jb->tile(jb->s, jb->weights, k, jb->out);
}

void fl_compose_sparse(const fl_sparse_maps *s, const float *weights, fl_threads *threads, float *out_rgba)
{
    if (!s || !weights || !out_rgba) return;
    job jb = {s, weights, out_rgba, pick_kernel(s)};
    fl_threads_run(threads, s->tiles, 16, compose_tiles, &jb);
}

int fl_compose_sparse_kernel(const fl_sparse_maps *s, const float *weights, float *out_rgba, int which)
{
    if (!s || !weights || !out_rgba) return 0;
    job jb = {s, weights, out_rgba, kernel(s, which)};
    if (!jb.tile) return 0;
    compose_tiles(&jb, 0, s->tiles);
    return 1;
}

typedef struct interp_job { const fl_sparse_maps *s; const float *const *keys; const float *c; float *out; int wide; } interp_job;

#ifdef FL_HAVE_X86
/* fl_interp_cpu on one tile row (8 texels, 2 × 4 per register): RGB = ((c0·K0 + c1·K1) + c2·K2) + c3·K3
 * as it sums (no FMA), A = the max of the keys' A (vmaxps picks as its ?: does) */
__attribute__((target("avx512f"))) static void interp_row_avx512(const float *const k4[4], const float c[4], float *out)
{
    const __m512 c0 = _mm512_set1_ps(c[0]), c1 = _mm512_set1_ps(c[1]), c2 = _mm512_set1_ps(c[2]), c3 = _mm512_set1_ps(c[3]);
    for (int q = 0; q < 32; q += 16) {
        __m512 a = _mm512_loadu_ps(k4[0] + q), b = _mm512_loadu_ps(k4[1] + q), d = _mm512_loadu_ps(k4[2] + q),
               e = _mm512_loadu_ps(k4[3] + q);
        __m512 rgb = _mm512_add_ps(_mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(c0, a), _mm512_mul_ps(c1, b)), _mm512_mul_ps(c2, d)),
                                   _mm512_mul_ps(c3, e));
        __m512 A = _mm512_max_ps(_mm512_max_ps(a, b), _mm512_max_ps(d, e));
        _mm512_storeu_ps(out + q, _mm512_mask_blend_ps(0x8888, rgb, A));
    }
}
#endif

static void interp_tiles(void *ctx, int k0, int k1)
{
    const interp_job *jb = ctx;
    const fl_sparse_maps *s = jb->s;
    for (int k = k0; k < k1; k++) {
        int bx, by, nx, ny;
        tile_box(s, k, &bx, &by, &nx, &ny);
        for (int y = 0; y < ny; y++) {
            size_t off = ((size_t)(by + y) * (size_t)s->w + (size_t)bx) * 4;
            const float *const k4[4] = {jb->keys[0] + off, jb->keys[1] + off, jb->keys[2] + off, jb->keys[3] + off};
#ifdef FL_HAVE_X86
            if (jb->wide && nx == T) {
                interp_row_avx512(k4, jb->c, jb->out + off);
                continue;
            }
#endif
            fl_interp_cpu((size_t)nx, k4, jb->c, jb->out + off);
        }
    }
}

void fl_interp_sparse(const fl_sparse_maps *s, const float *const keys[4], const float c[4], fl_threads *t, float *out)
{
    if (!s || !keys || !c || !out) return;
    interp_job jb = {s, keys, c, out, have_simd() >= 2};
    fl_threads_run(t, s->tiles, 16, interp_tiles, &jb);
}
