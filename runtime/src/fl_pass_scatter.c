/* fl_pass_scatter.c: texture-space subsurface scattering (d'Eon & Luebke, GPU Gems 3 ch. 14).
 * The irradiance is blurred by the six-Gaussian skin profile as successive separable blurs
 * (variances add: each step blurs the previous result by the difference), and the weighted
 * sum Σ w_i · G(v_i) ∗ E is built on the way. Steps are in mm on the surface (the stretch
 * map) and stay inside a chart (scatter_blur.frag). fl_scatter_cpu is the CPU reference. */
#include "fl_pass.h"
#include "fl_threads.h"

#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define SCATTER_AVX512 1
#endif

/* variances in mm², RGB weights (GPU Gems 3, ch. 14, table 14-1 / the issue) */
const float fl_skin_variance[6] = {0.0064f, 0.0484f, 0.187f, 0.567f, 1.99f, 7.41f};
const float fl_skin_weight[6][3] = {{0.233f, 0.455f, 0.649f}, {0.100f, 0.336f, 0.344f}, {0.118f, 0.198f, 0.0f},
                                    {0.113f, 0.007f, 0.007f}, {0.358f, 0.004f, 0.0f}, {0.078f, 0.0f, 0.0f}};
#define FL_SCATTER_TAPS 16   /* as in scatter_blur.frag */

/* One 1-D blur step over the covered texels list[b, e): the taps of scatter_blur.frag, weights
 * exp(-½(k·stride)²/σ²) by the recurrence w_k = w_{k-1}·a^(2k-1) (a = the weight at k = 1: one
 * scatter_exp per texel, not one per tap), a tap's chart is the source's A (as the shader: the irradiance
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

/* e^x for x in [-27.6, 0]: x = n·ln2 + r (|r| ≤ ½ln2, ln2 in two parts), e^r by its degree-6 Taylor
 * polynomial (Horner), times 2^n from the exponent bits; relative error < 2e-7. Plain multiplies
 * and adds (no fused ones): exp16 below does the same operations in 16 lanes, the same bits. */
#define EXP_ROUND 12582912.0f   /* 1.5·2²³: adding it rounds to an integer (to nearest even) */
#define EXP_C(k) (1.0f / (float)(k))
static inline float scatter_exp(float x)
{
    float n = (x * 1.44269504f + EXP_ROUND) - EXP_ROUND;
    float r = (x - n * 0.693145752f) - n * 1.42860677e-06f;
    float p = 1.0f + r * (1.0f + r * (0.5f + r * (EXP_C(6) + r * (EXP_C(24) + r * (EXP_C(120) + r * EXP_C(720))))));
    int32_t e = ((int32_t)n + 127) << 23;
    float two;
    memcpy(&two, &e, sizeof two);
    return p * two;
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

/* texel t of the list (the plain C code; the reference of blur_texels_avx512, which calls it for
 * some texels: not inlined there, where a compiler that contracts a·b + c would fuse them) */
__attribute__((noinline)) static void blur_one(const blur_job *j, int t)
{
    const int n = j->dx ? j->w : j->h;
    const ptrdiff_t step = j->dx ? 4 : 4 * (ptrdiff_t)j->w;
    const float sd = j->sd;
    {
        const scatter_texel tx = j->list[t];
        const size_t i = 4 * (size_t)tx.i;
        const float *st = j->stretch + i, *c = j->in + i;
        float mm = j->dx ? st[0] : st[1];
        float sigma = sd / (mm > 1e-6f ? mm : 1e-6f);
        sigma = sigma < 1e-3f ? 1e-3f : sigma > 64.0f ? 64.0f : sigma;
        int stride = ceil_pos(3.0f * sigma / (float)FL_SCATTER_TAPS);
        int taps = ceil_pos(3.5f * sigma / (float)stride);   /* out to 3.5 σ */
        if (taps > FL_SCATTER_TAPS) taps = FL_SCATTER_TAPS;
        const float chart = st[2], sf = (float)stride, ex = 0.5f * sf * sf / (sigma * sigma);
        float m0 = c[3] == chart ? 1.0f : 0.0f, wsum = m0;
        fl_v4 sum = m0 * load4(c);
        if (ex < 27.6f) {   /* else the nearest taps weigh < 1e-12 of the centre's */
            const float a = scatter_exp(-ex), a2 = a * a;
            const int pos = j->dx ? tx.x : tx.y;
            int lo = stride == 1 ? pos : pos / stride, hi = stride == 1 ? n - 1 - pos : (n - 1 - pos) / stride;
            lo = lo < taps ? lo : taps, hi = hi < taps ? hi : taps;
            const ptrdiff_t d = step * stride;
            if (lo == taps && hi == taps) {   /* both sides in one loop */
                float wt = 1.0f, r = a;
                for (int k = 1; k <= taps; k++) {
                    wt *= r, r *= a2;
                    const float *p = c - k * d, *q = c + k * d;
                    float mp = p[3] == chart ? wt : 0.0f, mq = q[3] == chart ? wt : 0.0f;
                    sum += mp * load4(p) + mq * load4(q), wsum += mp + mq;
                }
            } else {
                side(c, -d, lo, chart, 1.0f, a, a2, &sum, &wsum);
                side(c, d, hi, chart, 1.0f, a, a2, &sum, &wsum);
            }
        }
        float inv = wsum > 0.0f ? 1.0f / wsum : 0.0f, *o = j->out + i;
        o[0] = sum[0] * inv, o[1] = sum[1] * inv, o[2] = sum[2] * inv, o[3] = chart;
        if (!j->acc) return;
        float *ac = j->acc + i;
        for (int k = 0; k < 3; k++) ac[k] = (j->first ? 0.0f : ac[k]) + j->weight[k] * o[k];
        ac[3] = 1.0f;
    }
}

static void blur_texels(void *ctx, int b, int e)
{
    for (int t = b; t < e; t++) blur_one(ctx, t);
}

static int scalar_only = 0;   /* tests: the plain C code alone */
int fl_scatter_set_scalar(int on) { int was = scalar_only; scalar_only = on; return was; }
int fl_blurs_scalar(void) { return scalar_only; }

#ifdef SCATTER_AVX512
#define AVX512 __attribute__((target("avx512f")))
AVX512 static inline __m512 exp16(__m512 x)   /* scatter_exp in 16 lanes */
{
    const __m512 round = _mm512_set1_ps(EXP_ROUND);
    __m512 n = _mm512_sub_ps(_mm512_add_ps(_mm512_mul_ps(x, _mm512_set1_ps(1.44269504f)), round), round);
    __m512 r = _mm512_sub_ps(_mm512_sub_ps(x, _mm512_mul_ps(n, _mm512_set1_ps(0.693145752f))), _mm512_mul_ps(n, _mm512_set1_ps(1.42860677e-06f)));
    __m512 p = _mm512_set1_ps(EXP_C(720));
    static const float c[6] = {EXP_C(120), EXP_C(24), EXP_C(6), 0.5f, 1.0f, 1.0f};
    for (int k = 0; k < 6; k++) p = _mm512_add_ps(_mm512_set1_ps(c[k]), _mm512_mul_ps(r, p));
    __m512i e = _mm512_slli_epi32(_mm512_add_epi32(_mm512_cvttps_epi32(n), _mm512_set1_epi32(127)), 23);
    return _mm512_mul_ps(p, _mm512_castsi512_ps(e));
}

AVX512 static inline __m512i ceil16(__m512 x)   /* ceil_pos in 16 lanes */
{
    __m512i i = _mm512_cvttps_epi32(x);
    __mmask16 up = _mm512_cmp_ps_mask(_mm512_cvtepi32_ps(i), x, _CMP_LT_OQ);
    return _mm512_mask_add_epi32(i, up, i, _mm512_set1_epi32(1));
}

/* blur_one for 16 texels at a time, the same operations in the same order. The setup runs one
 * texel per lane; the taps 4 texels (RGBA each) per register: a tap of 4 neighbours in the map
 * (a run of covered texels: the common case) is one load, of others 4 masked loads, no gathers
 * (slow on this Xeon). The weight sum rides in A, where the tap's A is replaced by 1: the scalar
 * wsum's additions exactly. Lanes past their own tap count are left as they are. Texels whose
 * taps would cross the map's edge (blur_one's one-sided loops sum in another order) or need
 * another stride than the 16's first go to blur_one. */
AVX512 static inline __m512 spread(__m512 v, int g)   /* texels 4g..4g+3 of 16 lanes, each over its 4 channels */
{
    const __m512i idx = _mm512_add_epi32(_mm512_set_epi32(3, 3, 3, 3, 2, 2, 2, 2, 1, 1, 1, 1, 0, 0, 0, 0), _mm512_set1_epi32(4 * g));
    return _mm512_permutexvar_ps(idx, v);
}

static const uint16_t spread_mask[16] = {0x0000, 0x000f, 0x00f0, 0x00ff, 0x0f00, 0x0f0f, 0x0ff0, 0x0fff,
                                         0xf000, 0xf00f, 0xf0f0, 0xf0ff, 0xff00, 0xff0f, 0xfff0, 0xffff};

/* 4 texels' RGBA at p[l] + off (l = 0..3), those of `on` (4 lanes each; the rest 0, not read) */
AVX512 static inline __m512 load4_texels(const float *const p[4], ptrdiff_t off, int run, __mmask16 on)
{
    if (run) return _mm512_maskz_loadu_ps(on, p[0] + off);
    __m512 v = _mm512_setzero_ps();
    for (int l = 0; l < 4; l++) {
        const __mmask16 m = on & (__mmask16)(15u << (4 * l));
        if (m) v = _mm512_mask_loadu_ps(v, m, p[l] + off - 4 * l);
    }
    return v;
}

/* channel ch of 16 texels (s[g]: texels 4g..4g+3, RGBA) in 16 lanes */
AVX512 static inline __m512 channel16(const __m512 s[4], int ch)
{
    const __m512i idx = _mm512_add_epi32(_mm512_set_epi32(28, 24, 20, 16, 28, 24, 20, 16, 28, 24, 20, 16, 12, 8, 4, 0), _mm512_set1_epi32(ch));
    __m512 lo = _mm512_permutex2var_ps(s[0], idx, s[1]), hi = _mm512_permutex2var_ps(s[2], idx, s[3]);
    return _mm512_shuffle_f32x4(lo, hi, _MM_SHUFFLE(1, 0, 1, 0));   /* lanes 0-7 of each */
}

AVX512 static void blur_texels_avx512(void *ctx, int b, int e)
{
    const blur_job *j = ctx;
    const int n = j->dx ? j->w : j->h, step = j->dx ? 4 : 4 * j->w;
    const __m512 sd = _mm512_set1_ps(j->sd), zero = _mm512_setzero_ps(), one = _mm512_set1_ps(1.0f);
    const __mmask16 alpha = 0x8888;
    const float *wk = j->acc ? j->weight : (const float[3]){0, 0, 0};
    const __m512 weight = _mm512_set_ps(1, wk[2], wk[1], wk[0], 1, wk[2], wk[1], wk[0], 1, wk[2], wk[1], wk[0], 1, wk[2], wk[1], wk[0]);
    int t = b;
    for (; t + 16 <= e; t += 16) {
        const scatter_texel *tx = j->list + t;
        int32_t pp[16];
        const float *cin[16], *cst[16];
        int run[4];
        for (int l = 0; l < 16; l++) cin[l] = j->in + 4 * (size_t)tx[l].i, cst[l] = j->stretch + 4 * (size_t)tx[l].i, pp[l] = j->dx ? tx[l].x : tx[l].y;
        for (int g = 0; g < 4; g++) run[g] = tx[4 * g + 3].i - tx[4 * g].i == 3;
        const __m512i pos = _mm512_loadu_si512(pp);
        __m512 sg[4], cg[4];
        for (int g = 0; g < 4; g++) sg[g] = load4_texels(cst + 4 * g, 0, run[g], 0xffff), cg[g] = load4_texels(cin + 4 * g, 0, run[g], 0xffff);
        __m512 mm = channel16(sg, j->dx ? 0 : 1);
        const __m512 chart = channel16(sg, 2);
        const __m512 eps = _mm512_set1_ps(1e-6f), lo = _mm512_set1_ps(1e-3f), hi = _mm512_set1_ps(64.0f);
        mm = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(mm, eps, _CMP_GT_OQ), eps, mm);
        __m512 sigma = _mm512_div_ps(sd, mm);
        __mmask16 small = _mm512_cmp_ps_mask(sigma, lo, _CMP_LT_OQ), big = _mm512_cmp_ps_mask(sigma, hi, _CMP_GT_OQ);
        sigma = _mm512_mask_blend_ps(small, _mm512_mask_blend_ps(big, sigma, hi), lo);
        const __m512i stride = ceil16(_mm512_div_ps(_mm512_mul_ps(_mm512_set1_ps(3.0f), sigma), _mm512_set1_ps((float)FL_SCATTER_TAPS)));
        const __m512 sf = _mm512_cvtepi32_ps(stride);
        __m512i taps = ceil16(_mm512_div_ps(_mm512_mul_ps(_mm512_set1_ps(3.5f), sigma), sf));
        taps = _mm512_min_epi32(taps, _mm512_set1_epi32(FL_SCATTER_TAPS));
        const __m512 ex = _mm512_div_ps(_mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(0.5f), sf), sf), _mm512_mul_ps(sigma, sigma));
        /* the taps' lanes: ex < 27.6, taps·stride texels free on both sides, the 16's stride */
        const __mmask16 taps_on = _mm512_cmp_ps_mask(ex, _mm512_set1_ps(27.6f), _CMP_LT_OQ);
        const __m512i reach = _mm512_mullo_epi32(taps, stride);
        __mmask16 full = taps_on & _mm512_cmpge_epi32_mask(pos, reach) &
                         _mm512_cmpge_epi32_mask(_mm512_sub_epi32(_mm512_set1_epi32(n - 1), pos), reach);
        int32_t sv[16], tv[16];
        _mm512_storeu_si512(sv, stride), _mm512_storeu_si512(tv, taps);
        const int common = full ? sv[__builtin_ctz(full)] : 1;
        full &= _mm512_cmpeq_epi32_mask(stride, _mm512_set1_epi32(common));
        const __mmask16 edge = taps_on & ~full, mine = (__mmask16)~edge;
        const __m512 a = exp16(_mm512_sub_ps(zero, ex)), a2 = _mm512_mul_ps(a, a);
        __m512 sum[4], wt[4], r[4], a2g[4], chartg[4];
        __m512i tapsg[4];
        __mmask16 fullg[4];
        for (int g = 0; g < 4; g++) {   /* the centre: m0 · (RGB, 1) (A: the weight sum) */
            chartg[g] = spread(chart, g);
            __m512 m0 = _mm512_maskz_mov_ps(_mm512_cmp_ps_mask(cg[g], chartg[g], _CMP_EQ_OQ), one);
            sum[g] = _mm512_mul_ps(_mm512_permute_ps(m0, 0xff), _mm512_mask_blend_ps(alpha, cg[g], one));
            wt[g] = one, r[g] = spread(a, g), a2g[g] = spread(a2, g);
            tapsg[g] = _mm512_permutexvar_epi32(_mm512_add_epi32(_mm512_set_epi32(3, 3, 3, 3, 2, 2, 2, 2, 1, 1, 1, 1, 0, 0, 0, 0), _mm512_set1_epi32(4 * g)), taps);
            fullg[g] = spread_mask[(full >> (4 * g)) & 15];
        }
        int most = 0;
        for (int l = 0; l < 16; l++) most = (full >> l & 1) && tv[l] > most ? tv[l] : most;
        const ptrdiff_t d = (ptrdiff_t)step * common;
        for (int k = 1; k <= most; k++) {
            for (int g = 0; g < 4; g++) {
                const __mmask16 on = fullg[g] & _mm512_cmpge_epi32_mask(tapsg[g], _mm512_set1_epi32(k));
                if (!on) continue;
                wt[g] = _mm512_mask_mul_ps(wt[g], on, wt[g], r[g]), r[g] = _mm512_mask_mul_ps(r[g], on, r[g], a2g[g]);
                const __m512 pv = load4_texels(cin + 4 * g, -k * d, run[g], on), qv = load4_texels(cin + 4 * g, k * d, run[g], on);
                __m512 mp = _mm512_mul_ps(wt[g], _mm512_permute_ps(_mm512_maskz_mov_ps(_mm512_cmp_ps_mask(pv, chartg[g], _CMP_EQ_OQ), one), 0xff));
                __m512 mq = _mm512_mul_ps(wt[g], _mm512_permute_ps(_mm512_maskz_mov_ps(_mm512_cmp_ps_mask(qv, chartg[g], _CMP_EQ_OQ), one), 0xff));
                __m512 add = _mm512_add_ps(_mm512_mul_ps(mp, _mm512_mask_blend_ps(alpha, pv, one)), _mm512_mul_ps(mq, _mm512_mask_blend_ps(alpha, qv, one)));
                sum[g] = _mm512_mask_add_ps(sum[g], on, sum[g], add);
            }
        }
        for (int g = 0; g < 4; g++) {
            const __m512 w = _mm512_permute_ps(sum[g], 0xff);
            const __m512 inv = _mm512_maskz_div_ps(_mm512_cmp_ps_mask(w, zero, _CMP_GT_OQ), one, w);
            const __m512 og = _mm512_mask_blend_ps(alpha, _mm512_mul_ps(sum[g], inv), chartg[g]);
            for (int l = 0; l < 4; l++) {   /* each texel's RGBA: its 4 lanes */
                if (!(mine >> (4 * g + l) & 1)) continue;
                const size_t at = 4 * (size_t)tx[4 * g + l].i;
                const __mmask16 m = (__mmask16)(15u << (4 * l));
                _mm512_mask_storeu_ps(j->out + at - 4 * l, m, og);
                if (!j->acc) continue;
                const __m512 prev = j->first ? zero : _mm512_maskz_loadu_ps(m, j->acc + at - 4 * l);
                _mm512_mask_storeu_ps(j->acc + at - 4 * l, m, _mm512_mask_blend_ps(alpha, _mm512_add_ps(prev, _mm512_mul_ps(weight, og)), one));
            }
        }
        for (unsigned m = edge; m; m &= m - 1) blur_one(j, t + __builtin_ctz(m));
    }
    for (; t < e; t++) blur_one(j, t);
}

static int avx512_usable(void)
{
    static int have = -1;
    if (have < 0) __builtin_cpu_init(), have = __builtin_cpu_supports("avx512f") ? 1 : 0;
    return have;
}
#endif

/* the step's kernel: 16 lanes where the CPU has AVX-512 and the offsets fit its 32-bit gathers */
static fl_task_fn blur_kernel(int w, int h)
{
#ifdef SCATTER_AVX512
    if (!scalar_only && avx512_usable() && (size_t)w * (size_t)h * 4 < ((size_t)1 << 31)) return blur_texels_avx512;
#endif
    (void)w, (void)h;
    return blur_texels;
}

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
    fl_task_fn kernel = blur_kernel(w, h);
    for (int i = 0; i < 6; i++) {
        float sd = sqrtf(fl_skin_variance[i] - done);
        blur_job hj = {w, h, 1, sd, list, stretch, prev, tmp, NULL, NULL, 0};
        fl_threads_run(pool, count, 512, kernel, &hj);
        blur_job vj = {w, h, 0, sd, list, stretch, tmp, g, out, fl_skin_weight[i], i == 0};
        fl_threads_run(pool, count, 512, kernel, &vj);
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
    float *cpu_buf;                      /* irradiance (then each Gaussian), stretch, tmp, sum, the last input (irradiance,
                                          * stretch): 6 × size² RGBA */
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
    if (s->cpu_buf) p->cpu_bytes -= (size_t)s->cpu_size * (size_t)s->cpu_size * 24 * sizeof(float);
    s->cpu_kept = 0;
    if (s->cpu_list) p->cpu_bytes -= (size_t)s->cpu_size * (size_t)s->cpu_size * sizeof(scatter_texel);
    free(s->cpu_buf), s->cpu_buf = NULL, s->cpu_size = 0;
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
static fl_status scatter_cpu_run(fl_pass *p, fl_frame *fr)
{
    scatter_state *s = p->state;
    int size = fr->tex_w;
    size_t n = (size_t)size * (size_t)size * 4;
    fl_status st = FL_OK;
    if (s->cpu_size != size || !s->cpu_buf) {
        release_cpu(p);
        s->cpu_buf = malloc(6 * n * sizeof(float)), s->cpu_list = malloc(n / 4 * sizeof(scatter_texel));
        if (!s->cpu_buf || !s->cpu_list || size > 65536) {
            free(s->cpu_buf), free(s->cpu_list), s->cpu_buf = NULL, s->cpu_list = NULL;
            return fl_fail(FL_E_NOMEM, "scatter pass: out of memory (%d² CPU targets)", size);
        }
        s->cpu_size = size;
        p->cpu_bytes += 6 * n * sizeof(float) + n / 4 * sizeof(scatter_texel);
        st = fl_pass_texture(p, GL_RGBA32F, size, size, 1, &s->cpu_tex);
    }
    if (!st && (!s->read_fbo || s->read_from[0] != fr->irradiance_tex || s->read_from[1] != fr->stretch_tex)) {
        if (s->read_fbo) flgl.DeleteFramebuffers(1, &s->read_fbo), s->read_fbo = 0;
        GLuint t[2] = {fr->irradiance_tex, fr->stretch_tex};
        st = fl_pass_fbo(t, 2, size, size, NULL, &s->read_fbo);
        if (!st) s->read_from[0] = t[0], s->read_from[1] = t[1];
    }
    if (st) return st;
    fr->scatter_tex = s->cpu_tex;
    if (s->cpu_kept && fr->irradiance_gen && fr->irradiance_gen == s->kept_gen) return FL_OK;   /* the irradiance pass kept its own */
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
    flgl.BindTexture(GL_TEXTURE_2D, s->cpu_tex);
    flgl.PixelStorei(GL_UNPACK_ALIGNMENT, 4);
    flgl.TexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, size, size, GL_RGBA, GL_FLOAT, sum);
    flgl.BindTexture(GL_TEXTURE_2D, 0);
    st = fl_gl_check("scatter pass: upload");
    s->cpu_kept = !st, s->kept_gen = fr->irradiance_gen;
    return st;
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
