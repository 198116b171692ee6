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

AVX2 uint32_t fl_displace_avx2_positions(const fl_mesh_view *m, int w, int h, const float *map, uint32_t v0, uint32_t v1,
                                         float *pos)
{
    const __m128 one = _mm_set1_ps(1.0f);
    for (uint32_t v = v0; v < v1; v++) {
        const float *P = m->positions + 3 * (size_t)v;
        float *po = pos + 3 * (size_t)v;
        if (!(m->deform[v] > 0.5f)) { po[0] = P[0], po[1] = P[1], po[2] = P[2]; continue; }
        const float *uv = m->deform_uv + 2 * (size_t)v, *T = m->tangents + 4 * (size_t)v;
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
        __m128 Tv = _mm_loadu_ps(T), N = load_xyz(m->normals + 3 * (size_t)v), B = cross_xyz(N, Tv);
        __m128 d0 = _mm_shuffle_ps(d, d, 0x00), d1 = _mm_shuffle_ps(d, d, 0x55), d2 = _mm_shuffle_ps(d, d, 0xAA);
        __m128 s = _mm_add_ps(_mm_add_ps(_mm_mul_ps(Tv, d0), _mm_mul_ps(_mm_mul_ps(_mm_set1_ps(T[3]), B), d1)), _mm_mul_ps(N, d2));
        float o[4];
        _mm_storeu_ps(o, _mm_add_ps(load_xyz(P), s));
        po[0] = o[0], po[1] = o[1], po[2] = o[2];
    }
    return v1;
}

/* ring_normal (fl_displace.c) of one vertex, its x, y, z in one register: per ring triangle
 * two edges and their cross product by shuffles, summed in the ring's order. */
AVX2 void fl_displace_avx2_ring_normal(const fl_displace_rings *r, uint32_t v, const float *pos, float n[3])
{
    __m128 sum = _mm_setzero_ps();
    const uint32_t *t = r->tri + 3 * (size_t)r->first[v], *end = t + 3 * (size_t)r->count[v];
    for (; t < end; t += 3) {
        __m128 pc = load_xyz(pos + 3 * (size_t)t[0]);
        __m128 a = _mm_sub_ps(load_xyz(pos + 3 * (size_t)t[1]), pc), b = _mm_sub_ps(load_xyz(pos + 3 * (size_t)t[2]), pc);
        sum = _mm_add_ps(sum, cross_xyz(a, b));
    }
    float o[4];
    _mm_storeu_ps(o, sum);
    n[0] = o[0], n[1] = o[1], n[2] = o[2];
}

#else
int fl_displace_avx2_usable(void) { return 0; }
uint32_t fl_displace_avx2_positions(const fl_mesh_view *m, int w, int h, const float *map, uint32_t v0, uint32_t v1, float *pos)
{
    (void)m, (void)w, (void)h, (void)map, (void)v1, (void)pos;
    return v0;
}
void fl_displace_avx2_ring_normal(const fl_displace_rings *r, uint32_t v, const float *pos, float n[3])
{
    (void)r, (void)v, (void)pos, (void)n;   /* never called: fl_displace_avx2_usable() is 0 */
}
#endif
