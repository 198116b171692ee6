/* fl_irradiance_cpu.c: irradiance.frag's texture-space irradiance and stretch in C (the CPU path
 * under llvmpipe, fl_pass_irradiance.c). In texture space a texel's triangle and barycentrics never
 * change (the deformation UV is fixed), nor do its texture samples (albedo, normal map, wrinkle
 * maps: read back once from the shader's FL_IRR_STATIC variant, so they are llvmpipe's own
 * filtering). What moves is the point, its normal, the wrinkle factor s and the shadow: those are
 * rebuilt here per frame from the displaced vertices, the CPU's s and the CPU's blurred VSM moments,
 * with visible.glsl's, skin_surface.glsl's, shadow.glsl's and lights.glsl's arithmetic. Not bit for
 * bit llvmpipe's (its rounding, fused products, rsqrt): test_passes bounds the difference. */
#include "fl_pass.h"
#include "fl_threads.h"

#include <math.h>
#include <string.h>

typedef struct irr_job {
    const fl_frame *fr;
    int size;
    const fl_irr_texel *t;
    float *irr, *stretch;
    fl_lights l;
} irr_job;

static inline float dot3(const float *a, const float *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static inline void normalize3(float *v)
{
    float r = 1.0f / sqrtf(dot3(v, v));
    v[0] *= r, v[1] *= r, v[2] *= r;
}

/* skin_surface.glsl's fl_in_frame: ts in the frame (t made ⟂ n, B = w·(n × T), n), into n */
static void in_frame(float *n, const float *t, float w, const float *ts)
{
    float d = dot3(n, t), T[3] = {t[0] - n[0] * d, t[1] - n[1] * d, t[2] - n[2] * d};
    float l = sqrtf(dot3(T, T));
    if (l < 1e-6f) return;
    T[0] /= l, T[1] /= l, T[2] /= l;
    float B[3] = {n[1] * T[2] - n[2] * T[1], n[2] * T[0] - n[0] * T[2], n[0] * T[1] - n[1] * T[0]}, r[3];
    for (int k = 0; k < 3; k++) r[k] = T[k] * ts[0] + w * B[k] * ts[1] + n[k] * ts[2];
    normalize3(r);
    memcpy(n, r, sizeof r);
}

/* texture() of a w × h R32F map at (u, v) (v up: row 1 − v), bilinear, clamped to the edge */
static float bilinear1(const float *px, int w, int h, float u, float v)
{
    float x = u * (float)w - 0.5f, y = (1.0f - v) * (float)h - 0.5f, fx0 = floorf(x), fy0 = floorf(y);
    float fx = x - fx0, fy = y - fy0;
    int x0 = (int)fx0, y0 = (int)fy0, x1 = x0 + 1, y1 = y0 + 1;
    x0 = x0 < 0 ? 0 : x0 > w - 1 ? w - 1 : x0, x1 = x1 < 0 ? 0 : x1 > w - 1 ? w - 1 : x1;
    y0 = y0 < 0 ? 0 : y0 > h - 1 ? h - 1 : y0, y1 = y1 < 0 ? 0 : y1 > h - 1 ? h - 1 : y1;
    const float *r0 = px + (size_t)y0 * (size_t)w, *r1 = px + (size_t)y1 * (size_t)w;
    float a = r0[x0] + (r0[x1] - r0[x0]) * fx, b = r1[x0] + (r1[x1] - r1[x0]) * fx;
    return a + (b - a) * fy;
}

/* the moments texel (x, y) of the map: the CPU's blurred box, the clear (1, 1) outside it */
static inline void moment_at(const fl_frame *fr, int x, int y, float *m)
{
    const int *b = fr->shadow_box;
    if (x < b[0] || x > b[2] || y < b[1] || y > b[3]) { m[0] = m[1] = 1.0f; return; }
    const float *q = fr->shadow_px + 2 * ((size_t)(y - b[1]) * (size_t)(b[2] - b[0] + 1) + (size_t)(x - b[0]));
    m[0] = q[0], m[1] = q[1];
}

/* shadow.glsl's lookup at the model point p: 0 where it is off the map (lit), else 1 and the
 * bilinear moments m and the light depth *t */
static int shadow_moments(const fl_frame *fr, const float *p, float *m, float *t)
{
    const float *vp = fr->light_vp;
    float c[4];
    for (int r = 0; r < 4; r++) c[r] = vp[r] * p[0] + vp[4 + r] * p[1] + vp[8 + r] * p[2] + vp[12 + r];
    float sx = c[0] / c[3] * 0.5f + 0.5f, sy = c[1] / c[3] * 0.5f + 0.5f;
    *t = c[2] / c[3] * 0.5f + 0.5f;
    if (!(sx >= 0.0f && sy >= 0.0f && sx <= 1.0f && sy <= 1.0f)) return 0;
    const int n = fr->opt->shadow_size;   /* (the map's size; outside shadow_box it holds the clear, 1, 1) */
    float x = sx * (float)n - 0.5f, y = sy * (float)n - 0.5f, fx0 = floorf(x), fy0 = floorf(y);
    float fx = x - fx0, fy = y - fy0;
    int x0 = (int)fx0, y0 = (int)fy0, x1 = x0 + 1, y1 = y0 + 1;
    x0 = x0 < 0 ? 0 : x0, y0 = y0 < 0 ? 0 : y0, x1 = x1 > n - 1 ? n - 1 : x1, y1 = y1 > n - 1 ? n - 1 : y1;
    float a[2], b[2], c2[2], d[2];
    moment_at(fr, x0, y0, a), moment_at(fr, x1, y0, b), moment_at(fr, x0, y1, c2), moment_at(fr, x1, y1, d);
    for (int k = 0; k < 2; k++) {
        float lo = a[k] + (b[k] - a[k]) * fx, hi = c2[k] + (d[k] - c2[k]) * fx;
        m[k] = lo + (hi - lo) * fy;
    }
    return 1;
}

/* shadow.glsl's fl_shadow at the model point p */
static float shadow_at(const fl_frame *fr, const float *p)
{
    float m[2], t;
    if (!fr->shadow_tex || !shadow_moments(fr, p, m, &t)) return 1.0f;
    return fl_vsm_visibility(m[0], m[1], t, FL_VSM_MIN_VARIANCE, FL_VSM_BLEED);
}

void fl_irr_texel_place(fl_irr_texel *t, const fl_mesh_view *m, const uint32_t *indices, uint32_t tri, uint32_t texel, int size)
{
    /* visible.glsl under FL_TEXSPACE: barycentrics at the texel centre of the triangle at its
     * deformation UV (affine, so dFdx/dFdy of anything interpolated are these slopes) */
    const uint32_t *vi = indices + 3 * (size_t)tri;
    float s[3][2], l[3];
    for (int k = 0; k < 3; k++) t->v[k] = vi[k], s[k][0] = m->deform_uv[2 * vi[k]] * (float)size, s[k][1] = m->deform_uv[2 * vi[k] + 1] * (float)size;
    const float qx = (float)(texel % (uint32_t)size) + 0.5f, qy = (float)(texel / (uint32_t)size) + 0.5f;
    for (int k = 0; k < 3; k++) {
        const float *a = s[(k + 1) % 3], *c = s[(k + 2) % 3];
        l[k] = (a[0] - qx) * (c[1] - qy) - (a[1] - qy) * (c[0] - qx);
    }
    const float inv = 1.0f / (l[0] + l[1] + l[2]);
    t->texel = texel;
    memset(t->tan, 0, sizeof t->tan), memset(t->tan0, 0, sizeof t->tan0), memset(t->duv, 0, sizeof t->duv);
    for (int k = 0; k < 3; k++) {
        const float *a = s[(k + 1) % 3], *c = s[(k + 2) % 3];
        t->w[k] = l[k] * inv, t->wx[k] = (a[1] - c[1]) * inv, t->wy[k] = (c[0] - a[0]) * inv;
        for (int i = 0; i < 4; i++) {
            t->tan[i] += t->w[k] * m->tangents[4 * (size_t)vi[k] + i];
            if (m->tangents_uv0) t->tan0[i] += t->w[k] * m->tangents_uv0[4 * (size_t)vi[k] + i];
        }
        t->duv[0] += t->w[k] * m->deform_uv[2 * vi[k]], t->duv[1] += t->w[k] * m->deform_uv[2 * vi[k] + 1];
    }
}

/* the texel's point, normal and position differences from the displaced vertices */
static inline void texel_point(const fl_frame *fr, const fl_irr_texel *tx, float *P, float *N, float *dx, float *dy)
{
    float p[3] = {0}, n[3] = {0}, x[3] = {0}, y[3] = {0};   /* (locals: the outputs could alias the inputs) */
    for (int k = 0; k < 3; k++) {
        const float *q = fr->displaced_px + 3 * (size_t)tx->v[k], *nk = fr->displaced_nrm + 3 * (size_t)tx->v[k];
        const float w = tx->w[k], wx = tx->wx[k], wy = tx->wy[k];
        for (int c = 0; c < 3; c++) p[c] += w * q[c], n[c] += w * nk[c], x[c] += wx * q[c], y[c] += wy * q[c];
    }
    memcpy(P, p, sizeof p), memcpy(N, n, sizeof n), memcpy(dx, x, sizeof x), memcpy(dy, y, sizeof y);
}

/* skin_surface.glsl's wrinkle factor clamp(gain · s(duv), −1, 1) */
static inline float wrinkle_at(const fl_frame *fr, const fl_irr_texel *tx)
{
    if (!(fr->surface_flags & 8u)) return 0.0f;
    float sw = fr->wrinkle_gain * bilinear1(fr->wrinkle_s_px, fr->map_w, fr->map_h, tx->duv[0], tx->duv[1]);
    return sw < -1.0f ? -1.0f : sw > 1.0f ? 1.0f : sw;
}

static void irr_texels_plain(const irr_job *j, int b, int e)
{
    const fl_frame *fr = j->fr;
    const unsigned flags = fr->surface_flags;
    const float mm = fr->mm_per_unit;
    for (int i = b; i < e; i++) {
        const fl_irr_texel *tx = j->t + i;
        float P[3], N[3], dx[3], dy[3], T[4], T0[4];
        texel_point(fr, tx, P, N, dx, dy);
        memcpy(T, tx->tan, sizeof T), memcpy(T0, tx->tan0, sizeof T0);
        /* skin_surface.glsl's fl_surface_normal(normalize(v_nrm), …) */
        normalize3(N), normalize3(N);
        if (flags & 1u) in_frame(N, T0, T0[3], tx->nmap);
        if (flags & 6u) {
            float sw = wrinkle_at(fr, tx), mz[3] = {0.0f, 0.0f, 1.0f};
            const float *to = sw > 0.0f && (flags & 2u) ? tx->wc : sw < 0.0f && (flags & 4u) ? tx->ws : NULL;
            float a = sw < 0.0f ? -sw : sw;
            if (to)
                for (int c = 0; c < 3; c++) mz[c] = mz[c] * (1.0f - a) + to[c] * a;
            normalize3(mz);
            in_frame(N, T, T[3], mz);
        }
        /* lights.glsl's fl_irradiance(n, fl_shadow(v_pos)) · √albedo */
        const fl_lights *L = &j->l;
        float h = 0.5f + 0.5f * dot3(N, L->up), vis = shadow_at(fr, P), E[3];
        for (int c = 0; c < 3; c++) E[c] = L->ground[c] * (1.0f - h) + L->sky[c] * h;
        for (int li = 0; li < 3; li++) {
            float d = dot3(N, L->dir + 3 * li);
            d = (d > 0.0f ? d : 0.0f) * (li == 0 ? vis : 1.0f);
            for (int c = 0; c < 3; c++) E[c] += L->rgb[3 * li + c] * d;
        }
        float *o = j->irr + 4 * (size_t)tx->texel, *st = j->stretch + 4 * (size_t)tx->texel;
        for (int c = 0; c < 3; c++) o[c] = E[c] * tx->alb[c];
        o[3] = tx->chart;
        st[0] = sqrtf(dot3(dx, dx)) * mm, st[1] = sqrtf(dot3(dy, dy)) * mm, st[2] = tx->chart, st[3] = 1.0f;
    }
}

#if defined(__x86_64__) && defined(__GNUC__)
/* Eight texels at a time (AVX2 + FMA): the point, the wrinkle factor and the shadow's moments are
 * gathered per texel in C, the normal, the frames, the VSM bound and the lights (their square roots
 * and divisions, chains that kept the plain loop waiting) run in the lanes. */
#include <immintrin.h>
#define IRR_AVX2 __attribute__((target("avx2,fma")))
typedef __m256 v8;
IRR_AVX2 static inline v8 v8s(float x) { return _mm256_set1_ps(x); }
IRR_AVX2 static inline v8 v8sel(v8 m, v8 a, v8 b) { return _mm256_blendv_ps(b, a, m); }   /* m ? a : b */
IRR_AVX2 static inline v8 v8dot(const v8 *a, const v8 *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
IRR_AVX2 static inline void v8norm(v8 *v)
{
    v8 r = v8s(1.0f) / _mm256_sqrt_ps(v8dot(v, v));
    v[0] *= r, v[1] *= r, v[2] *= r;
}
/* in_frame in the lanes where `on`: n = normalize(T·ts.x + w·(n × T)·ts.y + n·ts.z), T = t ⟂ n */
IRR_AVX2 static inline void v8in_frame(v8 *n, const v8 *t, v8 w, const v8 *ts, v8 on)
{
    v8 d = v8dot(n, t), T[3] = {t[0] - n[0] * d, t[1] - n[1] * d, t[2] - n[2] * d};
    v8 l = _mm256_sqrt_ps(v8dot(T, T)), il = v8s(1.0f) / _mm256_max_ps(l, v8s(1e-30f));
    on = _mm256_and_ps(on, _mm256_cmp_ps(l, v8s(1e-6f), _CMP_GE_OQ));
    T[0] *= il, T[1] *= il, T[2] *= il;
    v8 B[3] = {n[1] * T[2] - n[2] * T[1], n[2] * T[0] - n[0] * T[2], n[0] * T[1] - n[1] * T[0]}, r[3];
    for (int k = 0; k < 3; k++) r[k] = T[k] * ts[0] + w * B[k] * ts[1] + n[k] * ts[2];
    v8norm(r);
    for (int k = 0; k < 3; k++) n[k] = v8sel(on, r[k], n[k]);
}

IRR_AVX2 static void irr_texels8(const irr_job *j, int b)
{
    const fl_frame *fr = j->fr;
    const unsigned flags = fr->surface_flags;
    const fl_lights *L = &j->l;
    /* per lane: P, N, |dx|², |dy|², the wrinkle factor, moments, light depth, on the map */
    float g[16][8] __attribute__((aligned(32)));
    for (int l = 0; l < 8; l++) {
        const fl_irr_texel *tx = j->t + b + l;
        float P[3], N[3], dx[3], dy[3], m[2] = {1.0f, 1.0f}, t = 0.0f;
        texel_point(fr, tx, P, N, dx, dy);
        int in = fr->shadow_tex && shadow_moments(fr, P, m, &t);
        for (int c = 0; c < 3; c++) g[c][l] = N[c];
        g[3][l] = dot3(dx, dx), g[4][l] = dot3(dy, dy), g[5][l] = wrinkle_at(fr, tx);
        g[6][l] = m[0], g[7][l] = m[1], g[8][l] = t, g[9][l] = in ? 1.0f : 0.0f;
        for (int c = 0; c < 4; c++) g[10 + c][l] = tx->tan[c];
    }
    v8 N[3] = {_mm256_load_ps(g[0]), _mm256_load_ps(g[1]), _mm256_load_ps(g[2])};
    v8norm(N);
    float a[16][8] __attribute__((aligned(32)));   /* the static per-lane inputs, transposed */
    for (int l = 0; l < 8; l++) {
        const fl_irr_texel *tx = j->t + b + l;
        for (int c = 0; c < 4; c++) a[c][l] = tx->tan0[c];
        for (int c = 0; c < 3; c++) a[4 + c][l] = tx->nmap[c], a[7 + c][l] = tx->wc[c], a[10 + c][l] = tx->ws[c], a[13 + c][l] = tx->alb[c];
    }
    const v8 all = _mm256_castsi256_ps(_mm256_set1_epi32(-1)), zero = _mm256_setzero_ps(), one = v8s(1.0f);
    if (flags & 1u) {
        v8 t0[3] = {_mm256_load_ps(a[0]), _mm256_load_ps(a[1]), _mm256_load_ps(a[2])};
        v8 ts[3] = {_mm256_load_ps(a[4]), _mm256_load_ps(a[5]), _mm256_load_ps(a[6])};
        v8in_frame(N, t0, _mm256_load_ps(a[3]), ts, all);
    }
    if (flags & 6u) {
        v8 sw = _mm256_load_ps(g[5]), mz[3] = {zero, zero, one};
        v8 pos = _mm256_and_ps(_mm256_cmp_ps(sw, zero, _CMP_GT_OQ), (flags & 2u) ? all : zero);
        v8 neg = _mm256_and_ps(_mm256_cmp_ps(sw, zero, _CMP_LT_OQ), (flags & 4u) ? all : zero);
        v8 s = _mm256_max_ps(sw, -sw), s1 = one - s;
        for (int c = 0; c < 3; c++) {
            v8 wc = _mm256_load_ps(a[7 + c]), ws = _mm256_load_ps(a[10 + c]);
            mz[c] = v8sel(pos, mz[c] * s1 + wc * s, v8sel(neg, mz[c] * s1 + ws * s, mz[c]));
        }
        v8norm(mz);
        v8 t[3] = {_mm256_load_ps(g[10]), _mm256_load_ps(g[11]), _mm256_load_ps(g[12])};
        v8in_frame(N, t, _mm256_load_ps(g[13]), mz, all);
    }
    /* shadow.glsl's fl_vsm_visibility where the point is on the map */
    v8 m1 = _mm256_load_ps(g[6]), m2 = _mm256_load_ps(g[7]), t = _mm256_load_ps(g[8]) - v8s(FL_VSM_BIAS);
    v8 var = _mm256_max_ps(m2 - m1 * m1, v8s(FL_VSM_MIN_VARIANCE)), d = t - m1, p = var / (var + d * d);
    v8 vis = _mm256_min_ps(_mm256_max_ps((p - v8s(FL_VSM_BLEED)) / v8s(1.0f - FL_VSM_BLEED), zero), one);
    v8 lit = _mm256_or_ps(_mm256_cmp_ps(t, m1, _CMP_LE_OQ), _mm256_cmp_ps(_mm256_load_ps(g[9]), zero, _CMP_EQ_OQ));
    vis = v8sel(lit, one, vis);
    /* lights.glsl's fl_irradiance(n, vis) · √albedo */
    v8 up[3] = {v8s(L->up[0]), v8s(L->up[1]), v8s(L->up[2])}, h = v8s(0.5f) + v8s(0.5f) * v8dot(N, up), E[3];
    for (int c = 0; c < 3; c++) E[c] = v8s(L->ground[c]) * (one - h) + v8s(L->sky[c]) * h;
    for (int li = 0; li < 3; li++) {
        v8 ld[3] = {v8s(L->dir[3 * li]), v8s(L->dir[3 * li + 1]), v8s(L->dir[3 * li + 2])};
        v8 dd = _mm256_max_ps(v8dot(N, ld), zero);
        if (li == 0) dd *= vis;
        for (int c = 0; c < 3; c++) E[c] += v8s(L->rgb[3 * li + c]) * dd;
    }
    const v8 mm = v8s(fr->mm_per_unit);
    float o[5][8] __attribute__((aligned(32)));
    for (int c = 0; c < 3; c++) _mm256_store_ps(o[c], E[c] * _mm256_load_ps(a[13 + c]));
    _mm256_store_ps(o[3], _mm256_sqrt_ps(_mm256_load_ps(g[3])) * mm);
    _mm256_store_ps(o[4], _mm256_sqrt_ps(_mm256_load_ps(g[4])) * mm);
    for (int l = 0; l < 8; l++) {
        const fl_irr_texel *tx = j->t + b + l;
        float *ir = j->irr + 4 * (size_t)tx->texel, *st = j->stretch + 4 * (size_t)tx->texel;
        ir[0] = o[0][l], ir[1] = o[1][l], ir[2] = o[2][l], ir[3] = tx->chart;
        st[0] = o[3][l], st[1] = o[4][l], st[2] = tx->chart, st[3] = 1.0f;
    }
}

static int avx2_fma(void)
{
    static int have = -1;
    if (have < 0) __builtin_cpu_init(), have = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    return have;
}
#endif

static int plain_only;   /* tests: the plain C loop everywhere */
int fl_irradiance_set_plain(int on) { int was = plain_only; plain_only = on; return was; }

static void irr_texels(void *ctx, int b, int e)
{
    const irr_job *j = ctx;
#if defined(__x86_64__) && defined(__GNUC__)
    if (!plain_only && avx2_fma()) {
        for (; b + 8 <= e; b += 8) irr_texels8(j, b);
    }
#endif
    irr_texels_plain(j, b, e);
}

void fl_irradiance_cpu(const fl_frame *fr, int size, const fl_irr_texel *t, int count, float *irr, float *stretch)
{
    irr_job j;
    j.fr = fr, j.size = size, j.t = t, j.irr = irr, j.stretch = stretch;
    fl_pass_light_values(fr, &j.l);
    fl_threads_run(fr->pool, count, 512, irr_texels, &j);
}
