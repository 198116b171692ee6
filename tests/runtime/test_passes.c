/* test_passes.c: the render passes against their references (fl_pass.h).
 *   - VSM: a plane shadowed by a box, the light tilted: the shadow pass's moments give the
 *     analytic shadow (inside dark, outside lit with no acne, a soft edge of a few texels),
 *     and shadow.glsl (the composition's shadow debug view) matches the CPU Chebyshev bound.
 *   - Skin profile: the CPU blur of a one-texel impulse on a 25.6 mm patch (0.1 mm texels)
 *     reproduces the six-Gaussian sum per channel; the GL pass matches the CPU reference;
 *     a chart border neither darkens nor leaks.
 *   - GLSL snippets: #include expands once, an unknown include is an error naming the file. */
#include "fl_test.h"
#include "fl_pass.h"

#include <stdlib.h>

/* ---- a static scene drawn through the passes ---------------------------------------------- */
typedef struct scene { GLuint vao, vbo, ibo; uint32_t ni, nv; float pos[28 * 3]; uint32_t idx[42]; } scene;

static void quad(float *pos, float *nrm, uint32_t *idx, uint32_t *nv, uint32_t *ni, const float c[3], const float du[3],
                 const float dv[3])
{
    float n[3] = {du[1] * dv[2] - du[2] * dv[1], du[2] * dv[0] - du[0] * dv[2], du[0] * dv[1] - du[1] * dv[0]};
    float l = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (int k = 0; k < 4; k++) {
        float a = (k == 1 || k == 2) ? 1.0f : -1.0f, b = k >= 2 ? 1.0f : -1.0f;
        for (int i = 0; i < 3; i++) pos[3 * (*nv + k) + i] = c[i] + a * du[i] + b * dv[i], nrm[3 * (*nv + k) + i] = n[i] / l;
    }
    const uint32_t t[6] = {0, 1, 2, 0, 2, 3};
    for (int i = 0; i < 6; i++) idx[*ni + i] = *nv + t[i];
    *nv += 4, *ni += 6;
}

/* plane z = 0 over [-1, 1]², box [-0.25, 0.25]² × [0.3, 0.5] (6 faces) */
static void make_scene(scene *s)
{
    float pos[28 * 3], nrm[28 * 3], uv[28 * 2] = {0};
    uint32_t idx[42], nv = 0, ni = 0;
    const float P[3] = {0, 0, 0}, PX[3] = {1, 0, 0}, PY[3] = {0, 1, 0};
    quad(pos, nrm, idx, &nv, &ni, P, PX, PY);
    const float h = 0.25f, z0 = 0.3f, z1 = 0.5f, zc = 0.4f, hz = 0.1f;
    const float faces[6][9] = {{0, 0, z1, h, 0, 0, 0, h, 0},   {0, 0, z0, 0, h, 0, h, 0, 0},
                               {h, 0, zc, 0, h, 0, 0, 0, hz},  {-h, 0, zc, 0, 0, hz, 0, h, 0},
                               {0, h, zc, 0, 0, hz, h, 0, 0},  {0, -h, zc, h, 0, 0, 0, 0, hz}};
    for (int f = 0; f < 6; f++) quad(pos, nrm, idx, &nv, &ni, faces[f], faces[f] + 3, faces[f] + 6);
    flgl.GenVertexArrays(1, &s->vao);
    flgl.BindVertexArray(s->vao);
    flgl.GenBuffers(1, &s->vbo);
    flgl.BindBuffer(GL_ARRAY_BUFFER, s->vbo);
    size_t bp = nv * 12, bu = nv * 8;
    flgl.BufferData(GL_ARRAY_BUFFER, (GLsizeiptr)(2 * bp + bu), NULL, GL_STATIC_DRAW);
    flgl.BufferSubData(GL_ARRAY_BUFFER, 0, (GLsizeiptr)bp, pos);
    flgl.BufferSubData(GL_ARRAY_BUFFER, (GLintptr)bp, (GLsizeiptr)bp, nrm);
    flgl.BufferSubData(GL_ARRAY_BUFFER, (GLintptr)(2 * bp), (GLsizeiptr)bu, uv);
    flgl.VertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 0, (const void *)0);
    flgl.VertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 0, (const void *)bp);
    flgl.VertexAttribPointer(3, 2, GL_FLOAT, GL_FALSE, 0, (const void *)(2 * bp));
    flgl.VertexAttribPointer(4, 2, GL_FLOAT, GL_FALSE, 0, (const void *)(2 * bp));
    for (int a = 0; a < 5; a++)
        if (a != 2) flgl.EnableVertexAttribArray((GLuint)a);
    flgl.GenBuffers(1, &s->ibo);
    flgl.BindBuffer(GL_ELEMENT_ARRAY_BUFFER, s->ibo);
    flgl.BufferData(GL_ELEMENT_ARRAY_BUFFER, (GLsizeiptr)(ni * 4), idx, GL_STATIC_DRAW);
    flgl.BindVertexArray(0);
    s->ni = ni, s->nv = nv;
    memcpy(s->pos, pos, sizeof pos), memcpy(s->idx, idx, sizeof idx);
}

static float bilinear_rg(const float *rgba, int w, int h, float u, float v, int ch)
{
    float x = u * (float)w - 0.5f, y = v * (float)h - 0.5f;
    int x0 = (int)floorf(x), y0 = (int)floorf(y);
    float tx = x - (float)x0, ty = y - (float)y0, r = 0.0f;
    for (int j = 0; j < 2; j++)
        for (int i = 0; i < 2; i++) {
            int xi = x0 + i < 0 ? 0 : x0 + i >= w ? w - 1 : x0 + i, yi = y0 + j < 0 ? 0 : y0 + j >= h ? h - 1 : y0 + j;
            r += (i ? tx : 1 - tx) * (j ? ty : 1 - ty) * rgba[4 * ((size_t)yi * w + xi) + ch];
        }
    return r;
}

static void transform(const float m[16], const float p[3], float o[3])
{
    for (int r = 0; r < 3; r++) o[r] = m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r];
}

static void test_vsm_box(void)
{
    scene sc;
    make_scene(&sc);
    enum { S = 512 };
    fl_render_options ro;
    fl_render_default_options(&ro);
    ro.shadow_size = S, ro.quality = 2, ro.debug = FL_DEBUG_SHADOW;
    fl_view view = {{0}, {0, 0, 5}, {0.3f / 1.04403f, 0.0f, 1.0f / 1.04403f}};   /* light along (0.3, 0, 1) */
    fl_frame fr = {0};
    const float bounds[6] = {-1, -1, -0.05f, 1, 1, 0.55f};
    memcpy(fr.bounds, bounds, sizeof bounds);
    fr.mm_per_unit = 1, fr.view = &view, fr.opt = &ro, fr.vao = sc.vao, fr.index_count = sc.ni, fr.cpu_displaced = 1;
    fr.material = &fl_material_skin;
    fl_pass shadow = {&fl_pass_shadow, calloc(1, fl_pass_shadow.state_size), 1, 0, 0, 0};
    CHECK_STATUS(fl_pass_shadow.run(&shadow, &fr), FL_OK);
    CHECK(fr.shadow_tex != 0);
    float *mom = malloc((size_t)S * S * 16), *mom_gl = malloc((size_t)S * S * 16);
    CHECK_STATUS(fl_gl_read_rgba32f(fr.shadow_tex, S, S, mom), FL_OK);
    /* under llvmpipe the blur ran in C (fl_pass_cpu_blurs): the GL's two passes give the same moments */
    int was = fl_pass_set_cpu_blurs(0);
    CHECK_STATUS(fl_pass_shadow.run(&shadow, &fr), FL_OK);
    fl_pass_set_cpu_blurs(was);
    CHECK_STATUS(fl_gl_read_rgba32f(fr.shadow_tex, S, S, mom_gl), FL_OK);
    double blur_d = 0;
    for (int i = 0; i < S * S * 4; i++) blur_d = fmax(blur_d, fabs(mom[i] - mom_gl[i]));
    printf("  VSM blur in C (%s) vs the GL's passes: max |d| %.2e over %dx%d\n", fl_pass_cpu_blurs() ? "on" : "off here", blur_d, S, S);
    CHECK(blur_d < 1e-6);
    /* the C blur's AVX-512 rows (where the CPU has them) against its plain C rows: the same bits */
    was = fl_vsm_set_scalar(1);
    CHECK_STATUS(fl_pass_shadow.run(&shadow, &fr), FL_OK);
    fl_vsm_set_scalar(was);
    CHECK_STATUS(fl_gl_read_rgba32f(fr.shadow_tex, S, S, mom_gl), FL_OK);
    int plain_differ = 0;
    for (int i = 0; i < S * S * 4; i++) plain_differ += memcmp(&mom[i], &mom_gl[i], 4) != 0;
    printf("  VSM blur in C, plain C rows vs the default: %d floats differ\n", plain_differ);
    CHECK(plain_differ == 0);
    /* the face's moments rastered on the CPU (llvmpipe: fl_raster_depths + fl_raster_moments, the
     * vertices as the CPU displaced them) against the GL's draw: the same bits (both blurred in C) */
    fl_frame fc = fr;
    fl_view lit = view;   /* a light off both axes: every side slanted in x and y of the map */
    const float l2[3] = {0.3f, 0.25f, 1.0f}, ll = sqrtf(l2[0] * l2[0] + l2[1] * l2[1] + l2[2] * l2[2]);
    for (int k = 0; k < 3; k++) lit.light[k] = l2[k] / ll;
    fc.view = &lit, fc.displaced_px = sc.pos, fc.vertex_count = sc.nv, fc.ibo = sc.ibo, fc.indices = sc.idx;
    float *mom_cpu = malloc((size_t)S * S * 16), *mom_plain = malloc((size_t)S * S * 16);
    int n_cpu[3] = {0, 0, 0}, raster_differ = 0, plain_mom_differ = 0;
    for (int k = 0; k < 3; k++) {   /* k = 0: CPU raster, 1: GL draw, 2: CPU raster, plain C moments (new states: nothing kept) */
        fl_pass sh = {&fl_pass_shadow, calloc(1, fl_pass_shadow.state_size), 1, 0, 0, 0};
        fl_shadow_set_cpu_raster(k != 1);
        int was_m = fl_raster_moments_set_scalar(k == 2);
        CHECK_STATUS(fl_pass_shadow.run(&sh, &fc), FL_OK);
        fl_raster_moments_set_scalar(was_m);
        n_cpu[k] = fl_shadow_set_cpu_raster(1);
        CHECK_STATUS(fl_gl_read_rgba32f(fc.shadow_tex, S, S, k == 1 ? mom_gl : k ? mom_plain : mom_cpu), FL_OK);
        fl_pass_shadow.release(&sh);
        free(sh.state);
    }
    for (int i = 0; i < S * S * 4; i++)
        raster_differ += memcmp(&mom_cpu[i], &mom_gl[i], 4) != 0, plain_mom_differ += memcmp(&mom_plain[i], &mom_gl[i], 4) != 0;
    printf("  VSM face on the CPU raster (%d draws) vs the GL's draw: %d floats differ (plain C moments: %d)\n", n_cpu[0], raster_differ,
           plain_mom_differ);
    CHECK(!fl_pass_cpu_blurs() || (n_cpu[0] == 1 && n_cpu[2] == 1));
    CHECK(n_cpu[1] == 0);
    CHECK(raster_differ == 0 && plain_mom_differ == 0);
    free(mom_gl), free(mom_cpu), free(mom_plain);
    /* Analytic: (x, y, 0) is shadowed iff x + 0.3·z ∈ [−.25, .25] for some z ∈ [.3, .5], |y| ≤ .25:
     * x ∈ [−0.40, 0.16]. Edge distance in plane units; a texel is 2.99/512 ≈ 0.0058. */
    int in_n = 0, in_bad = 0, out_n = 0, out_bad = 0, soft = 0;
    double worst_out = 1.0, worst_in = 0.0, edge_lo = 1, edge_hi = -1;
    for (int j = 0; j < 200; j++)
        for (int i = 0; i < 200; i++) {
            float p[3] = {-0.9f + 1.8f * (float)i / 199.0f, -0.9f + 1.8f * (float)j / 199.0f, 0.0f}, s[3];
            transform(fr.light_vp, p, s);
            float u = 0.5f * s[0] + 0.5f, v = 0.5f * s[1] + 0.5f, t = 0.5f * s[2] + 0.5f;
            float vis = fl_vsm_visibility(bilinear_rg(mom, S, S, u, v, 0), bilinear_rg(mom, S, S, u, v, 1), t,
                                          FL_VSM_MIN_VARIANCE, FL_VSM_BLEED);
            float dx = fminf(p[0] + 0.40f, 0.16f - p[0]), dy = 0.25f - fabsf(p[1]);
            float d = fminf(dx, dy);   /* > 0 inside the analytic shadow */
            if (d > 0.03f) { in_n++; in_bad += vis > 0.05f; worst_in = fmax(worst_in, vis); }
            else if (d < -0.03f) { out_n++; out_bad += vis < 0.99f; worst_out = fmin(worst_out, vis); }
            if (fabsf(p[1]) < 0.1f && vis > 0.1f && vis < 0.9f && fabsf(dx) < 0.03f) {   /* the x edges */
                soft++;
                edge_lo = fmin(edge_lo, fabs(dx)), edge_hi = fmax(edge_hi, fabs(dx));
            }
        }
    printf("  VSM box: %d/%d points inside with vis > 0.05 (worst %.3f), %d/%d outside below 0.99 (worst %.4f), "
           "%d penumbra samples (10-90%%) within %.4f of the analytic edge\n",
           in_bad, in_n, worst_in, out_bad, out_n, worst_out, soft, edge_hi);
    CHECK(in_n > 1000 && in_bad == 0);
    CHECK(out_n > 10000 && out_bad == 0);   /* no acne: the lit plane never shadows itself */
    CHECK(soft >= 4);                       /* a soft edge, not a step */
    CHECK(edge_hi < 0.03);                  /* ... at the analytic edge */

    /* shadow.glsl through the composition's shadow debug view, camera straight down */
    enum { W = 128 };
    GLuint tex = 0, fbo = 0, rb = 0;
    CHECK_STATUS(fl_gl_texture_2d(GL_RGBA8, W, W, GL_RGBA, GL_UNSIGNED_BYTE, NULL, 0, &tex), FL_OK);
    CHECK_STATUS(fl_pass_fbo(&tex, 1, W, W, &rb, &fbo), FL_OK);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, fbo);
    flgl.Viewport(0, 0, W, W);
    flgl.ClearColor(0, 0, 0, 0);
    flgl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    const float mvp[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, -0.5f, 0, 0, 0, 0, 1};
    memcpy(view.mvp, mvp, sizeof mvp);
    fr.target_fbo = (GLint)fbo, fr.viewport[2] = fr.viewport[3] = W;
    fl_pass fin = {&fl_pass_final, calloc(1, fl_pass_final.state_size), 1, 0, 0, 0};
    CHECK_STATUS(fl_pass_final.run(&fin, &fr), FL_OK);
    uint8_t *px = malloc(W * W * 4);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, fbo);
    flgl.ReadPixels(0, 0, W, W, GL_RGBA, GL_UNSIGNED_BYTE, px);
    double sum = 0, worst = 0;
    int n = 0;
    for (int y = 0; y < W; y++)
        for (int x = 0; x < W; x++) {
            float p[3] = {((float)x + 0.5f) / W * 2 - 1, ((float)y + 0.5f) / W * 2 - 1, 0}, s[3];
            if (fabsf(p[0]) < 0.3f && fabsf(p[1]) < 0.3f) continue;   /* the box covers the plane here */
            transform(fr.light_vp, p, s);
            float u = 0.5f * s[0] + 0.5f, v = 0.5f * s[1] + 0.5f, t = 0.5f * s[2] + 0.5f;
            float vis = fl_vsm_visibility(bilinear_rg(mom, S, S, u, v, 0), bilinear_rg(mom, S, S, u, v, 1), t,
                                          FL_VSM_MIN_VARIANCE, FL_VSM_BLEED);
            double d = fabs(px[4 * (y * W + x)] / 255.0 - vis);
            sum += d, n++, worst = fmax(worst, d);
        }
    printf("  shadow.glsl vs fl_vsm_visibility over %d pixels: mean |d| %.4f, max %.4f\n", n, sum / n, worst);
    CHECK(n > 10000 && sum / n < 0.01 && worst < 0.15);
    fl_pass_final.release ? fl_pass_final.release(&fin) : (void)0;
    fl_pass_shadow.release(&shadow);
    free(shadow.state), free(fin.state), free(px), free(mom);
    flgl.DeleteFramebuffers(1, &fbo), flgl.DeleteRenderbuffers(1, &rb), flgl.DeleteTextures(1, &tex);
    flgl.DeleteVertexArrays(1, &sc.vao), flgl.DeleteBuffers(1, &sc.vbo), flgl.DeleteBuffers(1, &sc.ibo);
    CHECK_STATUS(fl_gl_check("test_vsm_box"), FL_OK);
}

/* ---- skin profile --------------------------------------------------------------------------- */
static float *patch_stretch(int w, int h, float mm)
{
    float *s = malloc((size_t)w * h * 16);
    for (int i = 0; i < w * h; i++) s[4 * i] = s[4 * i + 1] = mm, s[4 * i + 2] = 1, s[4 * i + 3] = 1;
    return s;
}

/* The blur of a one-texel impulse against the profile Σ w_i G(v_i, r), per channel.
 * Fine texels (0.1 mm: the narrowest Gaussian, σ = 0.08 mm, spans 0.8 texel; 25.6 mm patch):
 * against the profile at texel centres × texel area, relative L1 error < 0.5% and every
 * texel within 1% of the peak (a 10% error in the variances gives 4-5% L1: the bound can
 * tell). Coarse texels (0.3 mm, 38 mm patch: the two narrowest are sub-texel): the energy
 * within 0.6, 1, 2, 4 and 8 mm of the impulse within 0.03 of the profile's (each Gaussian
 * integrated over the texels). */
static void impulse(int n, float mm, double l1_bound, double peak_bound, double cum_bound)
{
    float *st = patch_stretch(n, n, mm), *in = calloc((size_t)n * n * 4, 4), *out = malloc((size_t)n * n * 16);
    for (int i = 0; i < n * n; i++) in[4 * i + 3] = 1;
    int c0 = n / 2;
    for (int k = 0; k < 3; k++) in[4 * (c0 * n + c0) + k] = 1.0f;
    fl_scatter_cpu(n, n, st, in, out);
    static const double radius[5] = {0.6, 1, 2, 4, 8};
    for (int ch = 0; ch < 3; ch++) {
        double l1 = 0, ref_sum = 0, got_sum = 0, peak_err = 0, peak = 0, cum_got[5] = {0}, cum_ref[5] = {0};
        for (int y = 0; y < n; y++)
            for (int x = 0; x < n; x++) {
                double r2 = ((x - c0) * (x - c0) + (y - c0) * (y - c0)) * (double)mm * mm, ref = 0, box = 0;
                for (int i = 0; i < 6; i++) {
                    double v = fl_skin_variance[i], sg = sqrt(2.0 * v);
                    ref += fl_skin_weight[i][ch] / (2 * 3.14159265358979 * v) * exp(-r2 / (2 * v)) * mm * mm;
                    double gx = 0.5 * (erf(((x - c0) + 0.5) * mm / sg) - erf(((x - c0) - 0.5) * mm / sg));
                    double gy = 0.5 * (erf(((y - c0) + 0.5) * mm / sg) - erf(((y - c0) - 0.5) * mm / sg));
                    box += fl_skin_weight[i][ch] * gx * gy;
                }
                double got = out[4 * (y * n + x) + ch];
                l1 += fabs(got - ref), ref_sum += ref, got_sum += got;
                peak = fmax(peak, ref), peak_err = fmax(peak_err, fabs(got - ref));
                for (int k = 0; k < 5; k++)
                    if (r2 <= radius[k] * radius[k]) cum_got[k] += got, cum_ref[k] += box;
            }
        double cum_err = 0;
        for (int k = 0; k < 5; k++) cum_err = fmax(cum_err, fabs(cum_got[k] - cum_ref[k]));
        printf("  impulse, %.1f mm texels, %c: energy %.5f, L1 error %.5f, max %.5f of the peak; energy within "
               "0.6/1/2/4/8 mm %.3f/%.3f/%.3f/%.3f/%.3f (profile %.3f/%.3f/%.3f/%.3f/%.3f)\n", mm, "RGB"[ch], got_sum,
               l1 / ref_sum, peak_err / peak, cum_got[0], cum_got[1], cum_got[2], cum_got[3], cum_got[4], cum_ref[0],
               cum_ref[1], cum_ref[2], cum_ref[3], cum_ref[4]);
        CHECK_NEAR(got_sum, 1.0, 2e-3);   /* the profile's weights add to 1 per channel */
        if (l1_bound > 0) CHECK(l1 / ref_sum < l1_bound && peak_err / peak < peak_bound);
        CHECK(cum_err < cum_bound);
    }
    free(st), free(in), free(out);
}

static void test_profile_impulse(void)
{
    impulse(256, 0.1f, 0.005, 0.01, 0.01);
    impulse(128, 0.3f, 0, 0, 0.03);
}

static void test_profile_gl_vs_cpu(void)
{
    enum { N = 128 };
    float *st = patch_stretch(N, N, 0.15f), *in = calloc((size_t)N * N * 4, 4), *cpu = malloc((size_t)N * N * 16);
    float *gl = malloc((size_t)N * N * 16);
    /* two charts side by side, a hole, and some structure: a bright square in chart 1 */
    for (int y = 0; y < N; y++)
        for (int x = 0; x < N; x++) {
            float *s = st + 4 * (y * N + x), *c = in + 4 * (y * N + x);
            s[2] = x < N / 2 ? 1.0f : 2.0f;
            if (x >= 90 && x < 100 && y >= 20 && y < 40) s[3] = 0;   /* not on the surface */
            c[3] = s[3] > 0.5f ? s[2] : 0.0f;   /* A: the chart on the surface (fl_scatter_gl) */
            float v = x < N / 2 ? 1.0f : 0.0f;
            if (x > 20 && x < 30 && y > 50 && y < 60) v = 4.0f;
            for (int k = 0; k < 3; k++) c[k] = s[3] > 0.5f ? v * (0.5f + 0.25f * (float)k) : 0.0f;
        }
    fl_scatter_cpu(N, N, st, in, cpu);
    /* its AVX-512 lanes (where the CPU has them) against the plain loop: the same bits, also on a stretch
     * that varies texel by texel (strides 1-4, taps cut by the borders, the centre alone) */
    float *st2 = malloc((size_t)N * N * 16), *o[2] = {malloc((size_t)N * N * 16), malloc((size_t)N * N * 16)};
    memcpy(st2, st, (size_t)N * N * 16);
    for (int i = 0; i < N * N; i++) st2[4 * i] *= 0.1f + (float)(i * 7 % 13), st2[4 * i + 1] *= 0.1f + (float)(i * 5 % 11);
    int bits_differ = 0, avx2_differ = 0;
    for (int v = 0; v < 2; v++) {
        const float *sv = v ? st2 : st;
        int was = fl_scatter_set_plain(1);
        fl_scatter_cpu(N, N, sv, in, o[0]);
        fl_scatter_set_plain(was);
        fl_scatter_cpu(N, N, sv, in, o[1]);
        for (int i = 0; i < N * N * 4; i++) bits_differ += memcmp(o[0] + i, o[1] + i, 4) != 0;
        if (!v) for (int i = 0; i < N * N * 4; i++) bits_differ += memcmp(o[0] + i, cpu + i, 4) != 0;
        if (fl_scatter_have_avx2()) {   /* the AVX2 kernel, forced where AVX-512F would run */
            int was2 = fl_scatter_set_avx2(1);
            fl_scatter_cpu(N, N, sv, in, o[1]);
            fl_scatter_set_avx2(was2);
            for (int i = 0; i < N * N * 4; i++) avx2_differ += memcmp(o[0] + i, o[1] + i, 4) != 0;
        }
    }
    printf("  profile in C, plain loop vs the default (AVX-512 where there): %d floats differ\n", bits_differ);
    printf("  profile in C, plain loop vs the AVX2 kernel%s: %d floats differ\n",
           fl_scatter_have_avx2() ? "" : " (no AVX2 here: not run)", avx2_differ);
    CHECK(bits_differ == 0);
    CHECK(avx2_differ == 0);
    free(st2), free(o[0]), free(o[1]);
    GLuint ti = 0, ts = 0, out = 0;
    CHECK_STATUS(fl_gl_texture_2d(GL_RGBA32F, N, N, GL_RGBA, GL_FLOAT, in, 0, &ti), FL_OK);
    CHECK_STATUS(fl_gl_texture_2d(GL_RGBA32F, N, N, GL_RGBA, GL_FLOAT, st, 0, &ts), FL_OK);
    fl_pass p = {&fl_pass_scatter, calloc(1, fl_pass_scatter.state_size), 1, 0, 0, 0};
    CHECK_STATUS(fl_scatter_gl(&p, ti, ts, N, &out), FL_OK);
    CHECK_STATUS(fl_gl_read_rgba32f(out, N, N, gl), FL_OK);
    double worst = 0, leak = 0, dark = 0;
    for (int y = 0; y < N; y++)
        for (int x = 0; x < N; x++) {
            const float *g = gl + 4 * (y * N + x), *c = cpu + 4 * (y * N + x);
            for (int k = 0; k < 4; k++) worst = fmax(worst, fabs(g[k] - c[k]));
            int far_from_square = x < 10 || x > 40 || y < 40 || y > 70;
            if (x >= N / 2) leak = fmax(leak, fabs(c[0]));   /* chart 2 had no light */
            else if (far_from_square) dark = fmax(dark, fabs(c[1] - 0.75));   /* chart 1: flat stays flat */
        }
    printf("  profile GL vs CPU (%dx%d, two charts, a hole): max |d| %.2e; chart border: leak %.2e, darkening %.2e\n",
           N, N, worst, leak, dark);
    CHECK(worst < 1e-4);
    CHECK(leak == 0.0);
    CHECK(dark < 1e-3);   /* the square's light is far enough not to reach */
    fl_pass_scatter.release(&p);
    free(p.state);
    flgl.DeleteTextures(1, &ti), flgl.DeleteTextures(1, &ts);
    free(st), free(in), free(cpu), free(gl);
}

static void test_snippets(void)
{
    char *src = NULL;
    CHECK_STATUS(fl_shader_build("final.frag", "FL_TEST 1", &src), FL_OK);
    CHECK(src && !strncmp(src, "#version 330 core\n#define FL_TEST 1\n", 36));
    CHECK(src && strstr(src, "float fl_skin_specular(") && !strstr(src, "#include"));
    const char *first = src ? strstr(src, "uniform int u_shadow_on;") : NULL;   /* included once only */
    CHECK(first && !strstr(first + 1, "uniform int u_shadow_on;"));
    free(src);
    CHECK_STATUS(fl_shader_build("no-such.frag", NULL, &src), FL_E_GL);
    CHECK(strstr(fl_last_error(), "no-such.frag") != NULL);
}

int main(void)
{
    fl_gl_context *ctx = NULL;
    if (fl_gl_context_create(FL_GL_OSMESA | FL_GL_EGL, 16, 16, &ctx)) {
        printf("no GL context: %s\n", fl_last_error());
        return 1;
    }
    RUN(test_snippets);
    RUN(test_profile_impulse);
    RUN(test_profile_gl_vs_cpu);
    RUN(test_vsm_box);
    fl_gl_context_destroy(ctx);
    return FL_TEST_REPORT();
}
