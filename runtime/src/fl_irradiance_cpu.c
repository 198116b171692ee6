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

/* shadow.glsl's fl_shadow at the model point p */
static float shadow_at(const fl_frame *fr, const float *p)
{
    if (!fr->shadow_tex) return 1.0f;
    const float *vp = fr->light_vp;
    float c[4];
    for (int r = 0; r < 4; r++) c[r] = vp[r] * p[0] + vp[4 + r] * p[1] + vp[8 + r] * p[2] + vp[12 + r];
    float sx = c[0] / c[3] * 0.5f + 0.5f, sy = c[1] / c[3] * 0.5f + 0.5f, sz = c[2] / c[3] * 0.5f + 0.5f;
    if (!(sx >= 0.0f && sy >= 0.0f && sx <= 1.0f && sy <= 1.0f)) return 1.0f;
    const int n = fr->opt->shadow_size;   /* (the map's size; outside shadow_box it holds the clear, 1, 1) */
    float x = sx * (float)n - 0.5f, y = sy * (float)n - 0.5f, fx0 = floorf(x), fy0 = floorf(y);
    float fx = x - fx0, fy = y - fy0;
    int x0 = (int)fx0, y0 = (int)fy0, x1 = x0 + 1, y1 = y0 + 1;
    x0 = x0 < 0 ? 0 : x0, y0 = y0 < 0 ? 0 : y0, x1 = x1 > n - 1 ? n - 1 : x1, y1 = y1 > n - 1 ? n - 1 : y1;
    float a[2], b[2], c2[2], d[2], m[2];
    moment_at(fr, x0, y0, a), moment_at(fr, x1, y0, b), moment_at(fr, x0, y1, c2), moment_at(fr, x1, y1, d);
    for (int k = 0; k < 2; k++) {
        float lo = a[k] + (b[k] - a[k]) * fx, hi = c2[k] + (d[k] - c2[k]) * fx;
        m[k] = lo + (hi - lo) * fy;
    }
    return fl_vsm_visibility(m[0], m[1], sz, FL_VSM_MIN_VARIANCE, FL_VSM_BLEED);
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

static void irr_texels(void *ctx, int b, int e)
{
    const irr_job *j = ctx;
    const fl_frame *fr = j->fr;
    const unsigned flags = fr->surface_flags;
    const float mm = fr->mm_per_unit;
    for (int i = b; i < e; i++) {
        const fl_irr_texel *tx = j->t + i;
        float P[3] = {0}, N[3] = {0}, dx[3] = {0}, dy[3] = {0}, T[4], T0[4];
        for (int k = 0; k < 3; k++) {
            const float *p = fr->displaced_px + 3 * (size_t)tx->v[k], *nk = fr->displaced_nrm + 3 * (size_t)tx->v[k];
            for (int c = 0; c < 3; c++)
                P[c] += tx->w[k] * p[c], N[c] += tx->w[k] * nk[c], dx[c] += tx->wx[k] * p[c], dy[c] += tx->wy[k] * p[c];
        }
        memcpy(T, tx->tan, sizeof T), memcpy(T0, tx->tan0, sizeof T0);
        /* skin_surface.glsl's fl_surface_normal(normalize(v_nrm), …) */
        normalize3(N), normalize3(N);
        if (flags & 1u) in_frame(N, T0, T0[3], tx->nmap);
        if (flags & 6u) {
            float sw = 0.0f;
            if (flags & 8u) {
                sw = fr->wrinkle_gain * bilinear1(fr->wrinkle_s_px, fr->map_w, fr->map_h, tx->duv[0], tx->duv[1]);
                sw = sw < -1.0f ? -1.0f : sw > 1.0f ? 1.0f : sw;
            }            float mz[3] = {0.0f, 0.0f, 1.0f};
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

void fl_irradiance_cpu(const fl_frame *fr, int size, const fl_irr_texel *t, int count, float *irr, float *stretch)
{
    irr_job j;
    j.fr = fr, j.size = size, j.t = t, j.irr = irr, j.stretch = stretch;
    fl_pass_light_values(fr, &j.l);
    fl_threads_run(fr->pool, count, 512, irr_texels, &j);
}
