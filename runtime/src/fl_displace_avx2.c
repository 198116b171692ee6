/* fl_displace_avx2.c: the CPU displacement (fl_displace.c) with AVX2 (VEX, 128-bit lanes):
 * one vertex at a time, its x, y, z (and a texel's RGBA) in one register. The plain C code's
 * operations in the same order, without fused multiply-adds (the target is "avx2" alone, so
 * none can be contracted): the same bits as fl_displace_cpu (tests/runtime/test_fast_paths.c).
 * Eight vertices per step, one per lane, measured slower here: the lanes' texels and ring
 * corners need gathers, slow on this Xeon. fl_displace.c keeps the rest of the normal in C.
 * Built on x86-64 with GCC or clang; the caller asks fl_displace_avx2_usable() first. */
#include "fl_displace_simd.h"

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#include <math.h>

int fl_displace_avx2_usable(void)
{
    static int have = -1;
    if (have < 0) __builtin_cpu_init(), have = __builtin_cpu_supports("avx2") ? 1 : 0;
    return have;
}

#define AVX2 __attribute__((target("avx2")))

/* p + TBN·D(uv) of one deforming vertex: the four texels' RGBA loaded whole, bilinear on all
 * channels at once, x, y, z of T, B, N in one register each. */
AVX2 static inline __m128 load_xyz(const float *p) { return _mm_maskload_ps(p, _mm_setr_epi32(-1, -1, -1, 0)); }

AVX2 static inline __m128 cross_xyz(__m128 a, __m128 b)   /* cross3: x = a1·b2 − a2·b1, … */
{
    __m128 a_yzx = _mm_shuffle_ps(a, a, _MM_SHUFFLE(3, 0, 2, 1)), b_zxy = _mm_shuffle_ps(b, b, _MM_SHUFFLE(3, 1, 0, 2));
    __m128 a_zxy = _mm_shuffle_ps(a, a, _MM_SHUFFLE(3, 1, 0, 2)), b_yzx = _mm_shuffle_ps(b, b, _MM_SHUFFLE(3, 0, 2, 1));
    return _mm_sub_ps(_mm_mul_ps(a_yzx, b_zxy), _mm_mul_ps(a_zxy, b_yzx));
}

enum { AHEAD = 16 };   /* vertices */

AVX2 uint32_t fl_displace_avx2_positions(const fl_mesh_view *m, int w, int h, const float *map, uint32_t v0, uint32_t v1,
                                         float *pos)
{
    const __m128 one = _mm_set1_ps(1.0f);
    for (uint32_t v = v0; v < v1; v++) {
        if (v + AHEAD < v1) {   /* the map rows of a vertex further on: a vertex's texels are anywhere in the map */
            const float *uv = m->deform_uv + 2 * (size_t)(v + AHEAD);
            int ix = (int)(uv[0] * (float)w - 0.5f), iy = (int)((1.0f - uv[1]) * (float)h - 0.5f);
            ix = ix < 0 ? 0 : ix >= w ? w - 1 : ix, iy = iy < 0 ? 0 : iy >= h ? h - 1 : iy;
            const float *t = map + ((size_t)iy * (size_t)w + (size_t)ix) * 4;
            _mm_prefetch((const char *)t, _MM_HINT_T0);
            if (iy + 1 < h) _mm_prefetch((const char *)(t + (size_t)w * 4), _MM_HINT_T0);
        }
        const float *P = m->positions + 3 * (size_t)v;
        float *po = pos + 3 * (size_t)v;
        if (!(m->deform[v] > 0.5f)) { po[0] = P[0], po[1] = P[1], po[2] = P[2]; continue; }
        const float *uv = m->deform_uv + 2 * (size_t)v, *T = fl_disp_tangent(m, v);
        float px = uv[0] * (float)w - 0.5f, py = (1.0f - uv[1]) * (float)h - 0.5f;
        float fx = floorf(px), fy = floorf(py);
        int ix = (int)fx, iy = (int)fy;
        int x0 = ix < 0 ? 0 : ix >= w ? w - 1 : ix, x1 = ix + 1 < 0 ? 0 : ix + 1 >= w ? w - 1 : ix + 1;
        int y0 = iy < 0 ? 0 : iy >= h ? h - 1 : iy, y1 = iy + 1 < 0 ? 0 : iy + 1 >= h ? h - 1 : iy + 1;
        const float *r0 = map + (size_t)y0 * (size_t)w * 4, *r1 = map + (size_t)y1 * (size_t)w * 4;
        __m128 tx = _mm_set1_ps(px - fx), ty = _mm_set1_ps(py - fy);
        __m128 omtx = _mm_sub_ps(one, tx), omty = _mm_sub_ps(one, ty);
        __m128 a = _mm_add_ps(_mm_mul_ps(_mm_loadu_ps(r0 + 4 * x0), omtx), _mm_mul_ps(_mm_loadu_ps(r0 + 4 * x1), tx));
        __m128 b = _mm_add_ps(_mm_mul_ps(_mm_loadu_ps(r1 + 4 * x0), omtx), _mm_mul_ps(_mm_loadu_ps(r1 + 4 * x1), tx));
        __m128 d = _mm_add_ps(_mm_mul_ps(a, omty), _mm_mul_ps(b, ty));
        __m128 Tv = _mm_loadu_ps(T), N = load_xyz(fl_disp_normal(m, v)), B = cross_xyz(N, Tv);
        __m128 d0 = _mm_shuffle_ps(d, d, 0x00), d1 = _mm_shuffle_ps(d, d, 0x55), d2 = _mm_shuffle_ps(d, d, 0xAA);
        __m128 s = _mm_add_ps(_mm_add_ps(_mm_mul_ps(Tv, d0), _mm_mul_ps(_mm_mul_ps(_mm_set1_ps(T[3]), B), d1)), _mm_mul_ps(N, d2));
        float o[4];
        _mm_storeu_ps(o, _mm_add_ps(load_xyz(P), s));
        po[0] = o[0], po[1] = o[1], po[2] = o[2];
    }
    return v1;
}

/* The displaced ring sums of rings [g0, g1): Σ over each ring's triangles, in triangle order,
 * of (p_a − p_c) × (p_b − p_c) at its corner c (ring_normal's terms and order). A triangle's
 * three corners share its edges e1 = p1 − p0, e2 = p2 − p0, e3 = p2 − p1: corner 0 is e1 × e2,
 * corner 1 e3 × (−e1) = e1 × e3 and corner 2 (−e2) × (−e3) = e2 × e3, the same bits (negation
 * is exact and rounding symmetric), so three subtractions and three shuffle pairs. */
AVX2 static inline __m128 yzx(__m128 a) { return _mm_shuffle_ps(a, a, _MM_SHUFFLE(3, 0, 2, 1)); }
AVX2 static inline __m128 zxy(__m128 a) { return _mm_shuffle_ps(a, a, _MM_SHUFFLE(3, 1, 0, 2)); }

AVX2 void fl_displace_avx2_ring_sums(const fl_mesh_view *m, const fl_displace_rings *r, const float *pos, uint32_t g0,
                                     uint32_t g1, float *sums)
{
    for (uint32_t g = g0; g < g1; g++) _mm_storeu_ps(sums + 4 * (size_t)g, _mm_setzero_ps());
    const uint32_t *f = m->indices, *end = f + m->index_count / 3 * 3, *group = r->group;
    const uint32_t span = g1 - g0;
    for (; f < end; f += 3) {
        uint32_t a = group[f[0]] - g0, b = group[f[1]] - g0, c = group[f[2]] - g0;   /* < span: a ring of this part */
        if (a >= span && b >= span && c >= span) continue;
        __m128 p0 = load_xyz(pos + 3 * (size_t)f[0]), p1 = load_xyz(pos + 3 * (size_t)f[1]), p2 = load_xyz(pos + 3 * (size_t)f[2]);
        __m128 e1 = _mm_sub_ps(p1, p0), e2 = _mm_sub_ps(p2, p0), e3 = _mm_sub_ps(p2, p1);
        __m128 e1a = yzx(e1), e1b = zxy(e1), e2a = yzx(e2), e2b = zxy(e2), e3a = yzx(e3), e3b = zxy(e3);
        float *s;   /* x × y = x_yzx · y_zxy − x_zxy · y_yzx (cross_xyz) */
        if (a < span) s = sums + 4 * ((size_t)a + g0), _mm_storeu_ps(s, _mm_add_ps(_mm_loadu_ps(s), _mm_sub_ps(_mm_mul_ps(e1a, e2b), _mm_mul_ps(e1b, e2a))));
        if (b < span) s = sums + 4 * ((size_t)b + g0), _mm_storeu_ps(s, _mm_add_ps(_mm_loadu_ps(s), _mm_sub_ps(_mm_mul_ps(e1a, e3b), _mm_mul_ps(e1b, e3a))));
        if (c < span) s = sums + 4 * ((size_t)c + g0), _mm_storeu_ps(s, _mm_add_ps(_mm_loadu_ps(s), _mm_sub_ps(_mm_mul_ps(e2a, e3b), _mm_mul_ps(e2b, e3a))));
    }
}

/* 8 vertices' x, y, z (24 floats) to and from one register per coordinate */
AVX2 static inline void load_soa8(const float *p, __m256 *x, __m256 *y, __m256 *z)
{
    __m256 m03 = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(p)), _mm_loadu_ps(p + 12), 1);
    __m256 m14 = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(p + 4)), _mm_loadu_ps(p + 16), 1);
    __m256 m25 = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(p + 8)), _mm_loadu_ps(p + 20), 1);
    __m256 xy = _mm256_shuffle_ps(m14, m25, _MM_SHUFFLE(2, 1, 3, 2)), yz = _mm256_shuffle_ps(m03, m14, _MM_SHUFFLE(1, 0, 2, 1));
    *x = _mm256_shuffle_ps(m03, xy, _MM_SHUFFLE(2, 0, 3, 0));
    *y = _mm256_shuffle_ps(yz, xy, _MM_SHUFFLE(3, 1, 2, 0));
    *z = _mm256_shuffle_ps(yz, m25, _MM_SHUFFLE(3, 0, 3, 1));
}

AVX2 static inline void store_soa8(float *p, __m256 x, __m256 y, __m256 z)
{
    __m256 rxy = _mm256_shuffle_ps(x, y, _MM_SHUFFLE(2, 0, 2, 0)), ryz = _mm256_shuffle_ps(y, z, _MM_SHUFFLE(3, 1, 3, 1));
    __m256 rzx = _mm256_shuffle_ps(z, x, _MM_SHUFFLE(3, 1, 2, 0));
    __m256 r03 = _mm256_shuffle_ps(rxy, rzx, _MM_SHUFFLE(2, 0, 2, 0)), r14 = _mm256_shuffle_ps(ryz, rxy, _MM_SHUFFLE(3, 1, 2, 0));
    __m256 r25 = _mm256_shuffle_ps(rzx, ryz, _MM_SHUFFLE(3, 1, 3, 1));
    _mm_storeu_ps(p, _mm256_castps256_ps128(r03)), _mm_storeu_ps(p + 4, _mm256_castps256_ps128(r14));
    _mm_storeu_ps(p + 8, _mm256_castps256_ps128(r25)), _mm_storeu_ps(p + 12, _mm256_extractf128_ps(r03, 1));
    _mm_storeu_ps(p + 16, _mm256_extractf128_ps(r14, 1)), _mm_storeu_ps(p + 20, _mm256_extractf128_ps(r25, 1));
}

AVX2 static inline __m256 dot8(__m256 ax, __m256 ay, __m256 az, __m256 bx, __m256 by, __m256 bz)
{
    return _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(ax, bx), _mm256_mul_ps(ay, by)), _mm256_mul_ps(az, bz));
}

/* normals_range (fl_displace.c) with the ring sums, eight vertices per step, each lane one
 * vertex: the same operations, the branches as blends. Returns where it stopped. */
AVX2 uint32_t fl_displace_avx2_normals(const fl_mesh_view *m, const fl_displace_rings *r, const float *sums, uint32_t v0,
                                       uint32_t v1, float *nrm)
{
    const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f), half = _mm256_set1_ps(0.5f), anti = _mm256_set1_ps(-0.999f);
    uint32_t v = v0;
    for (; v + 8 <= v1; v += 8) {
        __m256 Nx, Ny, Nz, ax, ay, az;
        load_soa8(m->normals + 3 * (size_t)v, &Nx, &Ny, &Nz);
        load_soa8(r->rest_normal + 3 * (size_t)v, &ax, &ay, &az);   /* n0: unit, or 0 */
        const uint32_t *g = r->group + v;
        __m256 s0 = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(sums + 4 * (size_t)g[0])), _mm_loadu_ps(sums + 4 * (size_t)g[4]), 1);
        __m256 s1 = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(sums + 4 * (size_t)g[1])), _mm_loadu_ps(sums + 4 * (size_t)g[5]), 1);
        __m256 s2 = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(sums + 4 * (size_t)g[2])), _mm_loadu_ps(sums + 4 * (size_t)g[6]), 1);
        __m256 s3 = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(sums + 4 * (size_t)g[3])), _mm_loadu_ps(sums + 4 * (size_t)g[7]), 1);
        __m256 t0 = _mm256_unpacklo_ps(s0, s1), t1 = _mm256_unpackhi_ps(s0, s1), t2 = _mm256_unpacklo_ps(s2, s3), t3 = _mm256_unpackhi_ps(s2, s3);
        __m256 bx = _mm256_shuffle_ps(t0, t2, 0x44), by = _mm256_shuffle_ps(t0, t2, 0xEE), bz = _mm256_shuffle_ps(t1, t3, 0x44);   /* n1 */
        __m256 d1 = dot8(bx, by, bz, bx, by, bz);
        __m256 ok = _mm256_and_ps(_mm256_cmp_ps(_mm256_loadu_ps(m->deform + v), half, _CMP_GT_OQ),
                                  _mm256_and_ps(_mm256_cmp_ps(dot8(ax, ay, az, ax, ay, az), zero, _CMP_GT_OQ), _mm256_cmp_ps(d1, zero, _CMP_GT_OQ)));
        if (_mm256_movemask_ps(ok)) {
            __m256 l = _mm256_sqrt_ps(d1);   /* > 0 where ok */
            bx = _mm256_div_ps(bx, l), by = _mm256_div_ps(by, l), bz = _mm256_div_ps(bz, l);
            __m256 vx = _mm256_sub_ps(_mm256_mul_ps(ay, bz), _mm256_mul_ps(az, by));   /* n0 × n1 */
            __m256 vy = _mm256_sub_ps(_mm256_mul_ps(az, bx), _mm256_mul_ps(ax, bz));
            __m256 vz = _mm256_sub_ps(_mm256_mul_ps(ax, by), _mm256_mul_ps(ay, bx));
            __m256 c = dot8(ax, ay, az, bx, by, bz);
            __m256 k = _mm256_div_ps(dot8(vx, vy, vz, Nx, Ny, Nz), _mm256_add_ps(one, c));
            __m256 nx = _mm256_sub_ps(_mm256_mul_ps(vy, Nz), _mm256_mul_ps(vz, Ny));   /* vx × N */
            __m256 ny = _mm256_sub_ps(_mm256_mul_ps(vz, Nx), _mm256_mul_ps(vx, Nz));
            __m256 nz = _mm256_sub_ps(_mm256_mul_ps(vx, Ny), _mm256_mul_ps(vy, Nx));
            __m256 flip = _mm256_cmp_ps(c, anti, _CMP_LT_OQ);   /* c < −0.999: n1 */
            __m256 rx = _mm256_blendv_ps(_mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(Nx, c), nx), _mm256_mul_ps(vx, k)), bx, flip);
            __m256 ry = _mm256_blendv_ps(_mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(Ny, c), ny), _mm256_mul_ps(vy, k)), by, flip);
            __m256 rz = _mm256_blendv_ps(_mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(Nz, c), nz), _mm256_mul_ps(vz, k)), bz, flip);
            __m256 lr = _mm256_sqrt_ps(dot8(rx, ry, rz, rx, ry, rz));
            __m256 pos = _mm256_and_ps(ok, _mm256_cmp_ps(lr, zero, _CMP_GT_OQ));   /* normalize3 divides only where l > 0 */
            rx = _mm256_blendv_ps(rx, _mm256_div_ps(rx, lr), pos);
            ry = _mm256_blendv_ps(ry, _mm256_div_ps(ry, lr), pos);
            rz = _mm256_blendv_ps(rz, _mm256_div_ps(rz, lr), pos);
            Nx = _mm256_blendv_ps(Nx, rx, ok), Ny = _mm256_blendv_ps(Ny, ry, ok), Nz = _mm256_blendv_ps(Nz, rz, ok);
        }
        store_soa8(nrm + 3 * (size_t)v, Nx, Ny, Nz);
    }
    return v;
}

#else
int fl_displace_avx2_usable(void) { return 0; }
uint32_t fl_displace_avx2_positions(const fl_mesh_view *m, int w, int h, const float *map, uint32_t v0, uint32_t v1, float *pos)
{
    (void)m, (void)w, (void)h, (void)map, (void)v1, (void)pos;
    return v0;
}
void fl_displace_avx2_ring_sums(const fl_mesh_view *m, const fl_displace_rings *r, const float *pos, uint32_t g0, uint32_t g1, float *sums)
{
    (void)m, (void)r, (void)pos, (void)g0, (void)g1, (void)sums;   /* never called: fl_displace_avx2_usable() is 0 */
}
uint32_t fl_displace_avx2_normals(const fl_mesh_view *m, const fl_displace_rings *r, const float *sums, uint32_t v0, uint32_t v1, float *nrm)
{
    (void)m, (void)r, (void)sums, (void)v1, (void)nrm;
    return v0;
}
#endif
