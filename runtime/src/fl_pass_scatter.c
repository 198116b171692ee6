/* fl_pass_scatter.c: texture-space subsurface scattering (d'Eon & Luebke, GPU Gems 3 ch. 14).
 * The irradiance is blurred by the six-Gaussian skin profile as successive separable blurs
 * (variances add: each step blurs the previous result by the difference), and the weighted
 * sum Σ w_i · G(v_i) ∗ E is built on the way. Steps are in mm on the surface (the stretch
 * map) and stay inside a chart (scatter_blur.frag). fl_scatter_cpu is the CPU reference. */
#include "fl_pass.h"
#include "fl_threads.h"

#ifdef __clang__   /* the AVX-512 / AVX2 lanes give blur_one's bits: no fused a·b + c (gcc -std=c11: off already) */
#pragma STDC FP_CONTRACT OFF
#endif
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

/* variances in mm², RGB weights (GPU Gems 3, ch. 14, table 14-1 / the issue) */
const float fl_skin_variance[6] = {0.0064f, 0.0484f, 0.187f, 0.567f, 1.99f, 7.41f};
const float fl_skin_weight[6][3] = {{0.233f, 0.455f, 0.649f}, {0.100f, 0.336f, 0.344f}, {0.118f, 0.198f, 0.0f},
                                    {0.113f, 0.007f, 0.007f}, {0.358f, 0.004f, 0.0f}, {0.078f, 0.0f, 0.0f}};
#define FL_SCATTER_TAPS 16   /* as in scatter_blur.frag */

/* One 1-D blur step over the covered texels list[b, e): the taps of scatter_blur.frag, weights
 * exp(-½(k·stride)²/σ²) by the recurrence w_k = w_{k-1}·a^(2k-1) (a = the weight at k = 1: one expf
 * per texel, not one per tap), a tap's chart is the source's A (as the shader: the irradiance
 * carries it, each step passes it on, the texels off the surface stay 0); where the nearest taps
 * weigh < 1e-12 of the centre's (σ < 0.135 texel) the centre alone (they cannot move a float
 * sum; no denormals). The vertical step also adds weight × the result into acc. */
typedef float fl_v4 __attribute__((vector_size(16)));
typedef struct scatter_texel { uint32_t i; uint16_t x, y; } scatter_texel;   /* a covered texel: index, column, row */
typedef struct blur_job {
    int w, h, dx;                 /* dx: 1 along x, 0 along y */
    float sd;                     /* √variance in mm */
    const scatter_texel *list;    /* the covered texels */
    const float *stretch, *in;
    float *out, *acc;             /* acc: NULL on the horizontal step */
    const float *weight;          /* the Gaussian's RGB weight (acc) */
    int first;                    /* acc starts here (= instead of +=) */
} blur_job;

static inline fl_v4 load4(const float *p) { fl_v4 v; memcpy(&v, p, sizeof v); return v; }
static inline int ceil_pos(float x) { int i = (int)x; return i + ((float)i < x); }   /* ceilf for x ≥ 0 (no libm call) */

/* a texel's Gaussian: its taps on each side (lo, hi ≤ taps; 0 where the centre alone), their stride, weight a at k = 1 */
typedef struct texel_taps { float chart, a, a2; int stride, taps, lo, hi; } texel_taps;
static inline __attribute__((always_inline)) texel_taps texel_setup(const blur_job *j, scatter_texel tx)
{
    const int n = j->dx ? j->w : j->h;
    const float *st = j->stretch + 4 * (size_t)tx.i;
    float mm = j->dx ? st[0] : st[1];
    float sigma = j->sd / (mm > 1e-6f ? mm : 1e-6f);
    sigma = sigma < 1e-3f ? 1e-3f : sigma > 64.0f ? 64.0f : sigma;
    int stride = ceil_pos(3.0f * sigma / (float)FL_SCATTER_TAPS);
    int taps = ceil_pos(3.5f * sigma / (float)stride);   /* out to 3.5 σ */
    if (taps > FL_SCATTER_TAPS) taps = FL_SCATTER_TAPS;
    const float sf = (float)stride, ex = 0.5f * sf * sf / (sigma * sigma);
    texel_taps s = {st[2], 0.0f, 0.0f, stride, 0, 0, 0};
    if (ex < 27.6f) {   /* else the nearest taps weigh < 1e-12 of the centre's */
        s.a = expf(-ex), s.a2 = s.a * s.a, s.taps = taps;
        const int pos = j->dx ? tx.x : tx.y;
        int lo = stride == 1 ? pos : pos / stride, hi = stride == 1 ? n - 1 - pos : (n - 1 - pos) / stride;
        s.lo = lo < taps ? lo : taps, s.hi = hi < taps ? hi : taps;
    }
    return s;
}

/* taps k = 1..n on one side (step d between taps); wt, r carry the weight recurrence */
static inline void side(const float *c, ptrdiff_t d, int n, float chart, float wt, float r, float a2, fl_v4 *sum, float *wsum)
{
    for (int k = 1; k <= n; k++) {
        wt *= r, r *= a2;
        const float *q = c + k * d;
        float m = q[3] == chart ? wt : 0.0f;
        *sum += m * load4(q), *wsum += m;
    }
}

static inline __attribute__((always_inline)) void blur_one(const blur_job *j, scatter_texel tx, texel_taps s)
{
    const size_t i = 4 * (size_t)tx.i;
    const float *c = j->in + i, chart = s.chart, a = s.a, a2 = s.a2;
    const ptrdiff_t d = (j->dx ? 4 : 4 * (ptrdiff_t)j->w) * s.stride;
    float m0 = c[3] == chart ? 1.0f : 0.0f, wsum = m0;
    fl_v4 sum = m0 * load4(c);
    if (s.lo == s.taps && s.hi == s.taps) {   /* both sides in one loop */
        float wt = 1.0f, r = a;
        for (int k = 1; k <= s.taps; k++) {
            wt *= r, r *= a2;
            const float *p = c - k * d, *q = c + k * d;
            float mp = p[3] == chart ? wt : 0.0f, mq = q[3] == chart ? wt : 0.0f;
            sum += mp * load4(p) + mq * load4(q), wsum += mp + mq;
        }
    } else {
        side(c, -d, s.lo, chart, 1.0f, a, a2, &sum, &wsum);
        side(c, d, s.hi, chart, 1.0f, a, a2, &sum, &wsum);
    }
    float inv = wsum > 0.0f ? 1.0f / wsum : 0.0f, *o = j->out + i;
    o[0] = sum[0] * inv, o[1] = sum[1] * inv, o[2] = sum[2] * inv, o[3] = chart;
    if (!j->acc) return;
    float *ac = j->acc + i;
    for (int k = 0; k < 3; k++) ac[k] = (j->first ? 0.0f : ac[k]) + j->weight[k] * o[k];
    ac[3] = 1.0f;
}

static void blur_texels(void *ctx, int b, int e)
{
    const blur_job *j = ctx;
    for (int t = b; t < e; t++) blur_one(j, j->list[t], texel_setup(j, j->list[t]));
}

static int scatter_plain = 0;
int fl_scatter_set_plain(int on) { int was = scatter_plain; scatter_plain = on; return was; }
static int scatter_avx2 = 0;
int fl_scatter_set_avx2(int on) { int was = scatter_avx2; scatter_avx2 = on; return was; }

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
/* texels tx[0..3] with setups stride, taps, lo, hi [0..3]: 1 = side by side (the list is increasing), one stride,
 * both sides in one loop (lo = hi = taps; or the centre alone); 2 = the same but one side then the other; 0 = not */
static inline int group4(const scatter_texel *tx, const int32_t *stride, const int32_t *taps, const int32_t *lo, const int32_t *hi)
{
    int both = 0, side = 0;
    if (tx[3].i != tx[0].i + 3) return 0;
    for (int k = 0; k < 4; k++) {
        if (stride[k] != stride[0]) return 0;
        if (lo[k] == taps[k] && hi[k] == taps[k]) both |= taps[k] > 0;
        else side = 1;
    }
    return both && side ? 0 : side ? 2 : 1;
}

/* the setups of 16 texels list[t, t+16) (texel_setup's operations lane by lane: the same bits; pos / stride
 * through floats is exact for pos < 2^16, stride ≤ 12), the one expf per texel scalar */
typedef struct taps16 { float chart[16], a[16], a2[16]; int32_t stride[16], taps[16], lo[16], hi[16]; } taps16;
__attribute__((target("avx512f"))) static void setup16(const blur_job *j, const scatter_texel *tx, taps16 *S)
{
    const __m512i e0 = _mm512_loadu_si512(tx), e1 = _mm512_loadu_si512(tx + 8);
    const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const __m512i idx = _mm512_permutex2var_epi32(e0, even, e1);
    const __m512i xy = _mm512_permutex2var_epi32(e0, _mm512_add_epi32(even, _mm512_set1_epi32(1)), e1);
    const __m512i pos = j->dx ? _mm512_and_si512(xy, _mm512_set1_epi32(0xffff)) : _mm512_srli_epi32(xy, 16);
    const __m512i at = _mm512_slli_epi32(idx, 2);
    const __m512 mm = _mm512_i32gather_ps(_mm512_add_epi32(at, _mm512_set1_epi32(j->dx ? 0 : 1)), j->stretch, 4);
    _mm512_storeu_ps(S->chart, _mm512_i32gather_ps(_mm512_add_epi32(at, _mm512_set1_epi32(2)), j->stretch, 4));
    const __m512 lim = _mm512_set1_ps(1e-6f), one = _mm512_set1_ps(1.0f);
    __m512 sigma = _mm512_div_ps(_mm512_set1_ps(j->sd), _mm512_mask_mov_ps(lim, _mm512_cmp_ps_mask(mm, lim, _CMP_GT_OQ), mm));
    sigma = _mm512_mask_mov_ps(sigma, _mm512_cmp_ps_mask(sigma, _mm512_set1_ps(64.0f), _CMP_GT_OQ), _mm512_set1_ps(64.0f));
    sigma = _mm512_mask_mov_ps(sigma, _mm512_cmp_ps_mask(sigma, _mm512_set1_ps(1e-3f), _CMP_LT_OQ), _mm512_set1_ps(1e-3f));
    __m512 x = _mm512_div_ps(_mm512_mul_ps(_mm512_set1_ps(3.0f), sigma), _mm512_set1_ps((float)FL_SCATTER_TAPS));
    __m512i stride = _mm512_cvttps_epi32(x);
    stride = _mm512_mask_add_epi32(stride, _mm512_cmp_ps_mask(_mm512_cvtepi32_ps(stride), x, _CMP_LT_OQ), stride, _mm512_set1_epi32(1));
    const __m512 sf = _mm512_cvtepi32_ps(stride);
    x = _mm512_div_ps(_mm512_mul_ps(_mm512_set1_ps(3.5f), sigma), sf);
    __m512i taps = _mm512_cvttps_epi32(x);
    taps = _mm512_mask_add_epi32(taps, _mm512_cmp_ps_mask(_mm512_cvtepi32_ps(taps), x, _CMP_LT_OQ), taps, _mm512_set1_epi32(1));
    taps = _mm512_min_epi32(taps, _mm512_set1_epi32(FL_SCATTER_TAPS));
    const __m512 ex = _mm512_div_ps(_mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(0.5f), sf), sf), _mm512_mul_ps(sigma, sigma));
    const __mmask16 near = _mm512_cmp_ps_mask(ex, _mm512_set1_ps(27.6f), _CMP_LT_OQ);
    const int n = j->dx ? j->w : j->h;
    __m512i lo = _mm512_cvttps_epi32(_mm512_div_ps(_mm512_cvtepi32_ps(pos), sf));
    __m512i hi = _mm512_cvttps_epi32(_mm512_div_ps(_mm512_cvtepi32_ps(_mm512_sub_epi32(_mm512_set1_epi32(n - 1), pos)), sf));
    _mm512_storeu_si512(S->stride, stride);
    _mm512_storeu_si512(S->taps, _mm512_maskz_mov_epi32(near, taps));
    _mm512_storeu_si512(S->lo, _mm512_maskz_mov_epi32(near, _mm512_min_epi32(lo, taps)));
    _mm512_storeu_si512(S->hi, _mm512_maskz_mov_epi32(near, _mm512_min_epi32(hi, taps)));
    float e[16];
    _mm512_storeu_ps(e, ex);
    for (int l = 0; l < 16; l++) S->a[l] = near >> l & 1 ? expf(-e[l]) : 0.0f;
    const __m512 av = _mm512_loadu_ps(S->a);
    _mm512_storeu_ps(S->a2, _mm512_mul_ps(av, av));
    (void)one;
}

static inline texel_taps taps_of(const taps16 *S, int l)
{
    return (texel_taps){S->chart[l], S->a[l], S->a2[l], S->stride[l], S->taps[l], S->lo[l], S->hi[l]};
}

/* 4 texels side by side in memory (consecutive in the list: i, i+1, i+2, i+3) with one stride: tap k of
 * the 4 is one 64-byte load (c ∓ k·d), each lane its own chart, weights and tap counts (masks: a lane
 * past its last tap adds nothing, a tap off its chart adds 0·tap as blur_one does). Per lane the same
 * operations in the same order as blur_one (no contraction: the same bits). S's lanes l0..l0+3. */
__attribute__((target("avx512f"))) static inline __m512 chart_weight(__m512 tap, __m512 chart, __m512 wt)
{
    __mmask16 eq = _mm512_cmp_ps_mask(_mm512_permute_ps(tap, 0xFF), chart, _CMP_EQ_OQ);   /* the tap's A == the lane's chart */
    return _mm512_maskz_mov_ps(eq, wt);
}

__attribute__((target("avx512f"))) static void blur4(const blur_job *j, scatter_texel tx, const taps16 *S, int l0, int both)
{
    const size_t i = 4 * (size_t)tx.i;
    const float *c = j->in + i;
    const ptrdiff_t d = (j->dx ? 4 : 4 * (ptrdiff_t)j->w) * S->stride[l0];
    const __m512i sp = _mm512_add_epi32(_mm512_set1_epi32(l0), _mm512_setr_epi32(0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3));
    const __m512 chart = _mm512_permutexvar_ps(sp, _mm512_loadu_ps(S->chart));
    const __m512 a = _mm512_permutexvar_ps(sp, _mm512_loadu_ps(S->a)), a2 = _mm512_permutexvar_ps(sp, _mm512_loadu_ps(S->a2));
    const __m512i lo = _mm512_permutexvar_epi32(sp, _mm512_loadu_si512(S->lo)), hi = _mm512_permutexvar_epi32(sp, _mm512_loadu_si512(S->hi));
    const __m512 cv = _mm512_loadu_ps(c);
    __m512 m0 = chart_weight(cv, chart, _mm512_set1_ps(1.0f)), wsum = m0, sum = _mm512_mul_ps(m0, cv);
    int nlo = 0, nhi = 0;
    for (int l = l0; l < l0 + 4; l++) nlo = S->lo[l] > nlo ? S->lo[l] : nlo, nhi = S->hi[l] > nhi ? S->hi[l] : nhi;
    if (both) {   /* every lane: lo = hi = taps */
        __m512 wt = _mm512_set1_ps(1.0f), r = a;
        for (int k = 1; k <= nlo; k++) {
            __mmask16 on = _mm512_cmp_epi32_mask(_mm512_set1_epi32(k), lo, _MM_CMPINT_LE);
            wt = _mm512_mask_mul_ps(wt, on, wt, r), r = _mm512_mask_mul_ps(r, on, r, a2);
            __m512 p = _mm512_maskz_loadu_ps(on, c - k * d), q = _mm512_maskz_loadu_ps(on, c + k * d);
            __m512 mp = chart_weight(p, chart, wt), mq = chart_weight(q, chart, wt);
            sum = _mm512_mask_add_ps(sum, on, sum, _mm512_add_ps(_mm512_mul_ps(mp, p), _mm512_mul_ps(mq, q)));
            wsum = _mm512_mask_add_ps(wsum, on, wsum, _mm512_add_ps(mp, mq));
        }
    } else {   /* left side, then right side */
        for (int sd = 0; sd < 2; sd++) {
            const __m512i n = sd ? hi : lo;
            const ptrdiff_t dd = sd ? d : -d;
            __m512 wt = _mm512_set1_ps(1.0f), r = a;
            for (int k = 1, kn = sd ? nhi : nlo; k <= kn; k++) {
                __mmask16 on = _mm512_cmp_epi32_mask(_mm512_set1_epi32(k), n, _MM_CMPINT_LE);
                wt = _mm512_mask_mul_ps(wt, on, wt, r), r = _mm512_mask_mul_ps(r, on, r, a2);
                __m512 q = _mm512_maskz_loadu_ps(on, c + k * dd), m = chart_weight(q, chart, wt);
                sum = _mm512_mask_add_ps(sum, on, sum, _mm512_mul_ps(m, q));
                wsum = _mm512_mask_add_ps(wsum, on, wsum, m);
            }
        }
    }
    __m512 inv = _mm512_maskz_div_ps(_mm512_cmp_ps_mask(wsum, _mm512_setzero_ps(), _CMP_GT_OQ), _mm512_set1_ps(1.0f), wsum);
    __m512 o = _mm512_mask_mov_ps(_mm512_mul_ps(sum, inv), 0x8888, chart);
    _mm512_storeu_ps(j->out + i, o);
    if (!j->acc) return;
    float *ac = j->acc + i;
    const float *w = j->weight;
    __m512 wv = _mm512_setr_ps(w[0], w[1], w[2], 0, w[0], w[1], w[2], 0, w[0], w[1], w[2], 0, w[0], w[1], w[2], 0);
    __m512 base = j->first ? _mm512_setzero_ps() : _mm512_loadu_ps(ac);
    _mm512_storeu_ps(ac, _mm512_mask_mov_ps(_mm512_add_ps(base, _mm512_mul_ps(wv, o)), 0x8888, _mm512_set1_ps(1.0f)));
}

/* 16 texels' setups at once, then from each texel on: 4 side by side with one stride and one kind of loop
 * (both sides / one side then the other) by blur4, else this one by blur_one; the last < 4 of the 16
 * start the next 16 (and the list's last < 16 are blur_one's) */
__attribute__((target("avx512f"))) static void blur_texels_avx512(void *ctx, int b, int e)
{
    const blur_job *j = ctx;
    const scatter_texel *list = j->list;
    int t = b;
    while (t + 16 <= e) {
        taps16 S;
        setup16(j, list + t, &S);
        int l = 0;
        while (l + 4 <= 16) {
            const scatter_texel *tx = list + t + l;
            const int g = group4(tx, S.stride + l, S.taps + l, S.lo + l, S.hi + l);
            if (g) blur4(j, tx[0], &S, l, g == 1), l += 4;
            else blur_one(j, tx[0], taps_of(&S, l)), l++;
        }
        t += l;
    }
    for (; t < e; t++) blur_one(j, list[t], texel_setup(j, list[t]));
}


/* The AVX2 kernel (CPUs without AVX-512F: Zen 2/3, Intel client cores): setup8 = setup16 on 8 lanes, blur4x2 =
 * blur4 with 2 texels per 256-bit register (4 texels in two registers). No FMA in its target: no contraction,
 * the plain loop's bits. AVX2 masks are all-ones lanes: a tap's chart compare ANDs wt (-> +0 off it), a lane
 * past its last tap keeps its sums (blend) and loads nothing (maskload: no read outside the target). */
typedef struct taps8 { float chart[8], a[8], a2[8]; int32_t stride[8], taps[8], lo[8], hi[8]; } taps8;
__attribute__((target("avx2"))) static void setup8(const blur_job *j, const scatter_texel *tx, taps8 *S)
{
    const __m256i pick = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);   /* (i, xy) pairs -> i's low half, xy's high */
    const __m256i e0 = _mm256_permutevar8x32_epi32(_mm256_loadu_si256((const __m256i *)tx), pick);
    const __m256i e1 = _mm256_permutevar8x32_epi32(_mm256_loadu_si256((const __m256i *)(tx + 4)), pick);
    const __m256i idx = _mm256_permute2x128_si256(e0, e1, 0x20), xy = _mm256_permute2x128_si256(e0, e1, 0x31);
    const __m256i pos = j->dx ? _mm256_and_si256(xy, _mm256_set1_epi32(0xffff)) : _mm256_srli_epi32(xy, 16);
    const __m256i at = _mm256_slli_epi32(idx, 2);
    const __m256 mm = _mm256_i32gather_ps(j->stretch, _mm256_add_epi32(at, _mm256_set1_epi32(j->dx ? 0 : 1)), 4);
    _mm256_storeu_ps(S->chart, _mm256_i32gather_ps(j->stretch, _mm256_add_epi32(at, _mm256_set1_epi32(2)), 4));
    const __m256 lim = _mm256_set1_ps(1e-6f), big = _mm256_set1_ps(64.0f), small = _mm256_set1_ps(1e-3f);
    __m256 sigma = _mm256_div_ps(_mm256_set1_ps(j->sd), _mm256_blendv_ps(lim, mm, _mm256_cmp_ps(mm, lim, _CMP_GT_OQ)));
    sigma = _mm256_blendv_ps(sigma, big, _mm256_cmp_ps(sigma, big, _CMP_GT_OQ));
    sigma = _mm256_blendv_ps(sigma, small, _mm256_cmp_ps(sigma, small, _CMP_LT_OQ));
    __m256 x = _mm256_div_ps(_mm256_mul_ps(_mm256_set1_ps(3.0f), sigma), _mm256_set1_ps((float)FL_SCATTER_TAPS));
    __m256i stride = _mm256_cvttps_epi32(x);   /* ceil_pos: + 1 where (float)i < x (the compare's all-ones = -1) */
    stride = _mm256_sub_epi32(stride, _mm256_castps_si256(_mm256_cmp_ps(_mm256_cvtepi32_ps(stride), x, _CMP_LT_OQ)));
    const __m256 sf = _mm256_cvtepi32_ps(stride);
    x = _mm256_div_ps(_mm256_mul_ps(_mm256_set1_ps(3.5f), sigma), sf);
    __m256i taps = _mm256_cvttps_epi32(x);
    taps = _mm256_sub_epi32(taps, _mm256_castps_si256(_mm256_cmp_ps(_mm256_cvtepi32_ps(taps), x, _CMP_LT_OQ)));
    taps = _mm256_min_epi32(taps, _mm256_set1_epi32(FL_SCATTER_TAPS));
    const __m256 ex = _mm256_div_ps(_mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.5f), sf), sf), _mm256_mul_ps(sigma, sigma));
    const __m256i near = _mm256_castps_si256(_mm256_cmp_ps(ex, _mm256_set1_ps(27.6f), _CMP_LT_OQ));
    const int n = j->dx ? j->w : j->h;
    __m256i lo = _mm256_cvttps_epi32(_mm256_div_ps(_mm256_cvtepi32_ps(pos), sf));
    __m256i hi = _mm256_cvttps_epi32(_mm256_div_ps(_mm256_cvtepi32_ps(_mm256_sub_epi32(_mm256_set1_epi32(n - 1), pos)), sf));
    _mm256_storeu_si256((__m256i *)S->stride, stride);
    _mm256_storeu_si256((__m256i *)S->taps, _mm256_and_si256(near, taps));
    _mm256_storeu_si256((__m256i *)S->lo, _mm256_and_si256(near, _mm256_min_epi32(lo, taps)));
    _mm256_storeu_si256((__m256i *)S->hi, _mm256_and_si256(near, _mm256_min_epi32(hi, taps)));
    float e[8];
    _mm256_storeu_ps(e, ex);
    const int nm = _mm256_movemask_ps(_mm256_castsi256_ps(near));
    for (int l = 0; l < 8; l++) S->a[l] = nm >> l & 1 ? expf(-e[l]) : 0.0f;
    const __m256 av = _mm256_loadu_ps(S->a);
    _mm256_storeu_ps(S->a2, _mm256_mul_ps(av, av));
}

static inline texel_taps taps8_of(const taps8 *S, int l)
{
    return (texel_taps){S->chart[l], S->a[l], S->a2[l], S->stride[l], S->taps[l], S->lo[l], S->hi[l]};
}

__attribute__((target("avx2"))) static inline __m256 chart_weight8(__m256 tap, __m256 chart, __m256 wt)
{
    return _mm256_and_ps(_mm256_cmp_ps(_mm256_permute_ps(tap, 0xFF), chart, _CMP_EQ_OQ), wt);   /* A == chart ? wt : +0 */
}

/* one register's 2 texels (S's lanes l, l+1: each 4 floats) over taps 1..n per lane; both: c - k·d and c + k·d */
typedef struct lanes2 { __m256 chart, a, a2, sum, wsum; __m256i lo, hi; const float *c; } lanes2;
__attribute__((target("avx2"))) static inline lanes2 lanes2_of(const taps8 *S, int l, const float *c)
{
    const __m256i sp = _mm256_add_epi32(_mm256_set1_epi32(l), _mm256_setr_epi32(0, 0, 0, 0, 1, 1, 1, 1));
    lanes2 L;
    L.chart = _mm256_permutevar8x32_ps(_mm256_loadu_ps(S->chart), sp);
    L.a = _mm256_permutevar8x32_ps(_mm256_loadu_ps(S->a), sp), L.a2 = _mm256_permutevar8x32_ps(_mm256_loadu_ps(S->a2), sp);
    L.lo = _mm256_permutevar8x32_epi32(_mm256_loadu_si256((const __m256i *)S->lo), sp);
    L.hi = _mm256_permutevar8x32_epi32(_mm256_loadu_si256((const __m256i *)S->hi), sp);
    L.c = c;
    const __m256 cv = _mm256_loadu_ps(c);
    L.wsum = chart_weight8(cv, L.chart, _mm256_set1_ps(1.0f)), L.sum = _mm256_mul_ps(L.wsum, cv);
    return L;
}

__attribute__((target("avx2"))) static inline void lanes2_both(lanes2 *L, ptrdiff_t d, int nk)
{
    __m256 wt = _mm256_set1_ps(1.0f), r = L->a;
    for (int k = 1; k <= nk; k++) {
        const __m256i on = _mm256_cmpgt_epi32(L->lo, _mm256_set1_epi32(k - 1));
        const __m256 onf = _mm256_castsi256_ps(on);
        r = _mm256_and_ps(r, onf), wt = _mm256_mul_ps(wt, r), r = _mm256_mul_ps(r, L->a2);   /* off: wt = r = +0 */
        const __m256 p = _mm256_maskload_ps(L->c - k * d, on), q = _mm256_maskload_ps(L->c + k * d, on);
        const __m256 mp = chart_weight8(p, L->chart, wt), mq = chart_weight8(q, L->chart, wt);
        L->sum = _mm256_blendv_ps(L->sum, _mm256_add_ps(L->sum, _mm256_add_ps(_mm256_mul_ps(mp, p), _mm256_mul_ps(mq, q))), onf);
        L->wsum = _mm256_add_ps(L->wsum, _mm256_add_ps(mp, mq));   /* off: + (+0): wsum ≥ +0 stays */
    }
}

__attribute__((target("avx2"))) static inline void lanes2_side(lanes2 *L, ptrdiff_t d, __m256i n, int nk)
{
    __m256 wt = _mm256_set1_ps(1.0f), r = L->a;
    for (int k = 1; k <= nk; k++) {
        const __m256i on = _mm256_cmpgt_epi32(n, _mm256_set1_epi32(k - 1));
        const __m256 onf = _mm256_castsi256_ps(on);
        r = _mm256_and_ps(r, onf), wt = _mm256_mul_ps(wt, r), r = _mm256_mul_ps(r, L->a2);
        const __m256 q = _mm256_maskload_ps(L->c + k * d, on), m = chart_weight8(q, L->chart, wt);
        L->sum = _mm256_blendv_ps(L->sum, _mm256_add_ps(L->sum, _mm256_mul_ps(m, q)), onf);
        L->wsum = _mm256_add_ps(L->wsum, m);
    }
}

__attribute__((target("avx2"))) static inline void lanes2_store(const blur_job *j, const lanes2 *L, size_t i)
{
    const __m256 pos = _mm256_cmp_ps(L->wsum, _mm256_setzero_ps(), _CMP_GT_OQ);
    const __m256 inv = _mm256_and_ps(pos, _mm256_div_ps(_mm256_set1_ps(1.0f), L->wsum));   /* wsum > 0 ? 1/wsum : 0 */
    const __m256 o = _mm256_blend_ps(_mm256_mul_ps(L->sum, inv), L->chart, 0x88);
    _mm256_storeu_ps(j->out + i, o);
    if (!j->acc) return;
    float *ac = j->acc + i;
    const float *w = j->weight;
    const __m256 wv = _mm256_setr_ps(w[0], w[1], w[2], 0, w[0], w[1], w[2], 0);
    const __m256 base = j->first ? _mm256_setzero_ps() : _mm256_loadu_ps(ac);
    _mm256_storeu_ps(ac, _mm256_blend_ps(_mm256_add_ps(base, _mm256_mul_ps(wv, o)), _mm256_set1_ps(1.0f), 0x88));
}

/* blur4 on AVX2: texels i..i+3 (S's lanes l0..l0+3, one stride) as two registers of 2 */
__attribute__((target("avx2"))) static void blur4x2(const blur_job *j, scatter_texel tx, const taps8 *S, int l0, int both)
{
    const size_t i = 4 * (size_t)tx.i;
    const ptrdiff_t d = (j->dx ? 4 : 4 * (ptrdiff_t)j->w) * S->stride[l0];
    lanes2 A = lanes2_of(S, l0, j->in + i), B = lanes2_of(S, l0 + 2, j->in + i + 8);
    int nlo[2] = {0, 0}, nhi[2] = {0, 0};
    for (int l = 0; l < 4; l++) {
        nlo[l / 2] = S->lo[l0 + l] > nlo[l / 2] ? S->lo[l0 + l] : nlo[l / 2];
        nhi[l / 2] = S->hi[l0 + l] > nhi[l / 2] ? S->hi[l0 + l] : nhi[l / 2];
    }
    if (both) lanes2_both(&A, d, nlo[0]), lanes2_both(&B, d, nlo[1]);   /* every lane: lo = hi = taps */
    else {
        lanes2_side(&A, -d, A.lo, nlo[0]), lanes2_side(&A, d, A.hi, nhi[0]);
        lanes2_side(&B, -d, B.lo, nlo[1]), lanes2_side(&B, d, B.hi, nhi[1]);
    }
    lanes2_store(j, &A, i), lanes2_store(j, &B, i + 8);
}

/* blur_texels_avx512's walk with 8 setups at a time */
__attribute__((target("avx2"))) static void blur_texels_avx2(void *ctx, int b, int e)
{
    const blur_job *j = ctx;
    const scatter_texel *list = j->list;
    int t = b;
    while (t + 8 <= e) {
        taps8 S;
        setup8(j, list + t, &S);
        int l = 0;
        while (l + 4 <= 8) {
            const scatter_texel *tx = list + t + l;
            const int g = group4(tx, S.stride + l, S.taps + l, S.lo + l, S.hi + l);
            if (g) blur4x2(j, tx[0], &S, l, g == 1), l += 4;
            else blur_one(j, tx[0], taps8_of(&S, l)), l++;
        }
        t += l;
    }
    for (; t < e; t++) blur_one(j, list[t], texel_setup(j, list[t]));
}

/* AVX-512F first, then AVX2, then the plain loop (scatter_avx2: tests run the AVX2 kernel on AVX-512 CPUs) */
static fl_task_fn blur_kernel(void)
{
    static int have = -1;
    if (have < 0) __builtin_cpu_init(), have = __builtin_cpu_supports("avx512f") ? 2 : __builtin_cpu_supports("avx2") ? 1 : 0;
    if (scatter_plain || !have) return blur_texels;
    return have == 2 && !scatter_avx2 ? blur_texels_avx512 : blur_texels_avx2;
}
int fl_scatter_have_avx2(void) { __builtin_cpu_init(); return __builtin_cpu_supports("avx2") != 0; }
#else
static fl_task_fn blur_kernel(void) { return blur_texels; }
int fl_scatter_have_avx2(void) { return 0; }
#endif

/* The profile over w×h RGBA with caller scratch: g, tmp (w·h·4 floats; g may be in, whose texels off
 * the surface are then set to 0), list (w·h). out: Σ w_i G_i, 0 off the surface, A 1 on it. */
static void scatter_steps(int w, int h, const float *stretch, const float *in, float *g, float *tmp, float *out,
                          scatter_texel *list, fl_threads *pool)
{
    int count = 0;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            size_t k = (size_t)y * w + x;
            float *cl[3] = {tmp + 4 * k, out + 4 * k, g + 4 * k};
            if (stretch[4 * k + 3] >= 0.5f) list[count++] = (scatter_texel){(uint32_t)k, (uint16_t)x, (uint16_t)y};
            else for (int b = 0; b < 3; b++) cl[b][0] = cl[b][1] = cl[b][2] = cl[b][3] = 0.0f;
        }
    const float *prev = in;
    float done = 0.0f;
    for (int i = 0; i < 6; i++) {
        float sd = sqrtf(fl_skin_variance[i] - done);
        blur_job hj = {w, h, 1, sd, list, stretch, prev, tmp, NULL, NULL, 0};
        fl_threads_run(pool, count, 512, blur_kernel(), &hj);
        blur_job vj = {w, h, 0, sd, list, stretch, tmp, g, out, fl_skin_weight[i], i == 0};
        fl_threads_run(pool, count, 512, blur_kernel(), &vj);
        done = fl_skin_variance[i];
        prev = g;
    }
}

void fl_scatter_cpu_threads(int w, int h, const float *stretch, const float *in, float *out, fl_threads *pool)
{
    size_t n = (size_t)w * (size_t)h * 4;
    float *g = malloc(n * sizeof(float)), *t = malloc(n * sizeof(float));
    scatter_texel *list = malloc((size_t)w * (size_t)h * sizeof *list);
    if (!g || !t || !list || w > 65536 || h > 65536) { free(g), free(t), free(list); memset(out, 0, n * sizeof(float)); return; }
    scatter_steps(w, h, stretch, in, g, t, out, list, pool);
    free(g), free(t), free(list);
}

void fl_scatter_cpu(int w, int h, const float *stretch, const float *in, float *out)
{
    fl_scatter_cpu_threads(w, h, stretch, in, out, NULL);
}

/* ---- where the blurs run ----------------------------------------------------------------- */
static int cpu_blurs = 1;   /* tests turn it off to run the GL passes under llvmpipe */
int fl_pass_set_cpu_blurs(int on) { int was = cpu_blurs; cpu_blurs = on; return was; }

int fl_pass_cpu_blurs(void)
{
    static unsigned epoch = 0;
    static int software = 0;   /* of the context of that epoch: 1 llvmpipe, -1 another GL */
    if (!software || epoch != fl_gl_epoch) {
        const char *r = (const char *)flgl.GetString(GL_RENDERER);
        software = r && strstr(r, "llvmpipe") ? 1 : -1, epoch = fl_gl_epoch;
    }
    return cpu_blurs && software > 0;
}

/* ---- GL pass ---------------------------------------------------------------------------- */
typedef struct scatter_state {
    int size;
    GLuint tmp, g[2], acc[2];            /* tmp: after the horizontal step; g: each Gaussian; acc: the sum */
    GLuint fbo_tmp, fbo_v[2];            /* fbo_v[i]: g[i] + acc[i] */
    GLuint coverage, attached;           /* the surface's depth mask (0: none), the one on the FBOs */
    fl_gl_cached_program prog;
    /* the CPU path: irradiance + stretch read back, blurred by scatter_steps, the sum uploaded */
    GLuint cpu_tex, read_fbo, read_from[2];
    int cpu_size;
    float *cpu_buf;                      /* irradiance (then each Gaussian), tmp, sum, then where read back: stretch, the last
                                          * input (irradiance, stretch): 6 × size² RGBA, else 3 (fl_irradiance_cpu's arrays) */
    size_t cpu_floats;
    int cpu_kept;                        /* cpu_tex holds the sum of that last input */
    unsigned kept_gen;                   /* of the irradiance drawn then (fr->irradiance_gen; 0: not known) */
    scatter_texel *cpu_list;             /* the covered texels (size²) */
} scatter_state;

static void release_cpu(fl_pass *p)
{
    scatter_state *s = p->state;
    if (s->read_fbo) flgl.DeleteFramebuffers(1, &s->read_fbo), s->read_fbo = 0;
    s->read_from[0] = s->read_from[1] = 0;
    fl_pass_texture_free(p, GL_RGBA32F, s->cpu_size, s->cpu_size, &s->cpu_tex);
    if (s->cpu_buf) p->cpu_bytes -= s->cpu_floats * sizeof(float);
    s->cpu_kept = 0;
    if (s->cpu_list) p->cpu_bytes -= (size_t)s->cpu_size * (size_t)s->cpu_size * sizeof(scatter_texel);
    free(s->cpu_buf), s->cpu_buf = NULL, s->cpu_size = 0, s->cpu_floats = 0;
    free(s->cpu_list), s->cpu_list = NULL;
}

static void release(fl_pass *p)
{
    scatter_state *s = p->state;
    release_cpu(p);
    GLuint f[3] = {s->fbo_tmp, s->fbo_v[0], s->fbo_v[1]};
    flgl.DeleteFramebuffers(3, f);
    s->fbo_tmp = s->fbo_v[0] = s->fbo_v[1] = 0;
    s->attached = 0;
    fl_pass_texture_free(p, GL_RGBA32F, s->size, s->size, &s->tmp);
    for (int i = 0; i < 2; i++) {
        fl_pass_texture_free(p, GL_RGBA32F, s->size, s->size, &s->g[i]);
        fl_pass_texture_free(p, GL_RGBA32F, s->size, s->size, &s->acc[i]);
    }
}

static fl_status build(fl_pass *p, int size)
{
    scatter_state *s = p->state;
    release(p);
    s->size = size;
    fl_status st = fl_pass_texture(p, GL_RGBA32F, size, size, 0, &s->tmp);
    for (int i = 0; i < 2 && !st; i++) {
        st = fl_pass_texture(p, GL_RGBA32F, size, size, 0, &s->g[i]);
        if (!st) st = fl_pass_texture(p, GL_RGBA32F, size, size, 1, &s->acc[i]);
        GLuint t[2] = {s->g[i], s->acc[i]};
        if (!st) st = fl_pass_fbo(t, 2, size, size, NULL, &s->fbo_v[i]);
    }
    if (!st) st = fl_pass_fbo(&s->tmp, 1, size, size, NULL, &s->fbo_tmp);
    /* cleared once: the blur writes covered texels only, and its taps read A = 0 as off the surface */
    GLuint f[3] = {s->fbo_tmp, s->fbo_v[0], s->fbo_v[1]};
    for (int i = 0; i < 3 && !st; i++) {
        flgl.BindFramebuffer(GL_FRAMEBUFFER, f[i]);
        flgl.ClearColor(0.0f, 0.0f, 0.0f, 0.0f);
        flgl.Clear(GL_COLOR_BUFFER_BIT);
    }
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    return st ? st : fl_gl_check("scatter targets");
}

fl_status fl_scatter_gl(fl_pass *p, GLuint irradiance, GLuint stretch, int size, GLuint *out)
{
    scatter_state *s = p->state;
    fl_status st = FL_OK;
    if (!s->tmp || s->size != size) st = build(p, size);
    if (!st) st = fl_gl_cached(&s->prog, "scatter blur", "quad.vert", "scatter_blur.frag");
    if (st) return st;
    GLuint pr = s->prog.id;
    if (s->attached != s->coverage) {   /* the blur runs on covered texels only: llvmpipe skips the rest early */
        GLuint f[3] = {s->fbo_tmp, s->fbo_v[0], s->fbo_v[1]};
        for (int i = 0; i < 3; i++) {
            flgl.BindFramebuffer(GL_FRAMEBUFFER, f[i]);
            flgl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, s->coverage, 0);
        }
        s->attached = s->coverage;
    }
    flgl.UseProgram(pr);
    flgl.Viewport(0, 0, size, size);
    if (s->coverage) fl_pass_covered_begin();   /* the surface's texels only */
    else flgl.Disable(GL_DEPTH_TEST);
    fl_pass_bind(pr, "u_stretch", 1, stretch);
    GLuint prev = irradiance;
    float done = 0.0f;
    for (int i = 0; i < 6 && !st; i++) {
        flgl.Uniform1f(flgl.GetUniformLocation(pr, "u_var"), fl_skin_variance[i] - done);
        done = fl_skin_variance[i];
        /* horizontal: prev → tmp */
        flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo_tmp);
        fl_pass_bind(pr, "u_src", 0, prev);
        fl_pass_bind(pr, "u_acc", 2, 0);
        flgl.Uniform2i(flgl.GetUniformLocation(pr, "u_dir"), 1, 0);
        flgl.Uniform1i(flgl.GetUniformLocation(pr, "u_accumulate"), 0);
        st = fl_gl_quad_draw();
        /* vertical: tmp → g[i%2], and acc[i%2] = acc[(i+1)%2] + w_i · g */
        int c = i % 2;
        flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo_v[c]);
        fl_pass_bind(pr, "u_src", 0, s->tmp);
        fl_pass_bind(pr, "u_acc", 2, s->acc[1 - c]);
        flgl.Uniform2i(flgl.GetUniformLocation(pr, "u_dir"), 0, 1);
        flgl.Uniform1i(flgl.GetUniformLocation(pr, "u_accumulate"), i == 0 ? 2 : 1);
        flgl.Uniform3f(flgl.GetUniformLocation(pr, "u_weight"), fl_skin_weight[i][0], fl_skin_weight[i][1], fl_skin_weight[i][2]);
        if (!st) st = fl_gl_quad_draw();
        prev = s->g[c];
    }
    fl_pass_unbind(3);
    fl_pass_covered_end();
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    if (!st) *out = s->acc[1];   /* step 5 wrote acc[1] */
    return st ? st : fl_gl_check("scatter pass");
}

/* Under llvmpipe: it runs each of the 12 blur steps as a full-target pass of a fragment shader
 * with a dynamic loop of texel fetches (~90 ms process CPU at ICT Medium, 256²); the same taps in
 * C on the worker threads cost a fraction, plus 2 read-backs and 1 upload. */
static fl_status upload_sum(scatter_state *s, fl_frame *fr, const float *sum)
{
    flgl.BindTexture(GL_TEXTURE_2D, s->cpu_tex);
    flgl.PixelStorei(GL_UNPACK_ALIGNMENT, 4);
    flgl.TexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, fr->tex_w, fr->tex_w, GL_RGBA, GL_FLOAT, sum);
    flgl.BindTexture(GL_TEXTURE_2D, 0);
    fl_status st = fl_gl_check("scatter pass: upload");
    s->cpu_kept = !st, s->kept_gen = fr->irradiance_gen;
    return st;
}

static fl_status scatter_cpu_run(fl_pass *p, fl_frame *fr)
{
    scatter_state *s = p->state;
    int size = fr->tex_w;
    size_t n = (size_t)size * (size_t)size * 4;
    fl_status st = FL_OK;
    const int in_c = fr->irradiance_px && fr->stretch_px;   /* computed in C (fl_irradiance_cpu): nothing to read back */
    const size_t floats = (in_c ? 3 : 6) * n;
    if (s->cpu_size != size || !s->cpu_buf || s->cpu_floats != floats) {
        release_cpu(p);
        s->cpu_buf = malloc(floats * sizeof(float)), s->cpu_list = malloc(n / 4 * sizeof(scatter_texel));
        if (!s->cpu_buf || !s->cpu_list || size > 65536) {
            free(s->cpu_buf), free(s->cpu_list), s->cpu_buf = NULL, s->cpu_list = NULL;
            return fl_fail(FL_E_NOMEM, "scatter pass: out of memory (%d² CPU targets)", size);
        }
        s->cpu_size = size, s->cpu_floats = floats;
        p->cpu_bytes += floats * sizeof(float) + n / 4 * sizeof(scatter_texel);
        st = fl_pass_texture(p, GL_RGBA32F, size, size, 1, &s->cpu_tex);
    }
    if (!st && !in_c && (!s->read_fbo || s->read_from[0] != fr->irradiance_tex || s->read_from[1] != fr->stretch_tex)) {
        if (s->read_fbo) flgl.DeleteFramebuffers(1, &s->read_fbo), s->read_fbo = 0;
        GLuint t[2] = {fr->irradiance_tex, fr->stretch_tex};
        st = fl_pass_fbo(t, 2, size, size, NULL, &s->read_fbo);
        if (!st) s->read_from[0] = t[0], s->read_from[1] = t[1];
    }
    if (st) return st;
    fr->scatter_tex = s->cpu_tex;
    if (s->cpu_kept && fr->irradiance_gen && fr->irradiance_gen == s->kept_gen) return FL_OK;   /* the irradiance pass kept its own */
    if (in_c) {   /* g, tmp, sum */
        s->cpu_kept = 0;
        float *g = s->cpu_buf;
        scatter_steps(size, size, fr->stretch_px, fr->irradiance_px, g, g + n, g + 2 * n, s->cpu_list, fr->pool);
        return upload_sum(s, fr, g + 2 * n);
    }
    float *irr = s->cpu_buf, *stretch = irr + n, *tmp = stretch + n, *sum = tmp + n, *last = sum + n;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, s->read_fbo);
    flgl.PixelStorei(GL_PACK_ALIGNMENT, 4);
    flgl.ReadBuffer(GL_COLOR_ATTACHMENT0);
    flgl.ReadPixels(0, 0, size, size, GL_RGBA, GL_FLOAT, irr);
    flgl.ReadBuffer(GL_COLOR_ATTACHMENT1);
    flgl.ReadPixels(0, 0, size, size, GL_RGBA, GL_FLOAT, stretch);
    flgl.ReadBuffer(GL_COLOR_ATTACHMENT0);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    st = fl_gl_check("scatter pass: read back");
    if (st) return st;
    /* the same irradiance and stretch as last time (a held face under a still light): the same sum */
    if (s->cpu_kept && !memcmp(last, irr, 2 * n * sizeof(float))) {
        s->kept_gen = fr->irradiance_gen;
        return FL_OK;
    }
    memcpy(last, irr, 2 * n * sizeof(float));
    s->cpu_kept = 0;
    scatter_steps(size, size, stretch, irr, irr, tmp, sum, s->cpu_list, fr->pool);
    return upload_sum(s, fr, sum);
}

static fl_status scatter_run(fl_pass *p, fl_frame *fr)
{
    if (!fr->irradiance_tex) return FL_OK;   /* the irradiance pass was skipped */
    if (fl_pass_cpu_blurs()) return scatter_cpu_run(p, fr);
    ((scatter_state *)p->state)->coverage = fr->coverage_depth;
    return fl_scatter_gl(p, fr->irradiance_tex, fr->stretch_tex, fr->tex_w, &fr->scatter_tex);
}

const fl_pass_ops fl_pass_scatter = {
    .name = "scatter", .stage = FL_STAGE_BLUR, .min_quality = 3, .state_size = sizeof(scatter_state),
    .run = scatter_run, .release = release,
};
