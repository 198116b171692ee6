/* test_wrinkle.c: the wrinkle factor s (fl_wrinkle.c, wrinkle.frag) on a sphere of radius R
 * laid out in two charts (one hemisphere each, longitude × latitude, a one-texel gap), with
 * maps of known strain: chart 1 squeezed, D = −k·(arc lengths from the chart's centre along
 * the parallel and the meridian), a true strain of −k in both directions, so s = +k; chart 2
 * stretched by the same field with +k, s = −k. The stage divides by one texel spacing for
 * the whole map (the equator's), so along the parallels it sees cos(lat)·k: the expected s
 * is k·(1 + cos(lat)·du/dv)/2 per texel, exactly (the fields are linear along each
 * difference, so central and one-sided differences are exact). Checks the sign everywhere,
 * that value, that the charts never mix at their border, and GL == CPU. */
#include "fl_test.h"
#include "fl_gl.h"

enum { W = 64, H = 32, HALF = W / 2 };
#define PI_F 3.14159265358979f
#define R 5.0f
#define K 0.12f

static float chart[W * H], D[4 * W * H], s_cpu[W * H];

/* texel (x, y) of chart c (c = 0: x < HALF - 1, c = 1: x > HALF, a one-texel gap between) */
static void make_maps(float *spacing)
{
    /* longitude spans π per chart over HALF-1 texels, latitude π over H texels */
    float du = PI_F / (HALF - 1), dv = PI_F / H;
    *spacing = R * dv;                       /* square texels along the equator: R·du·cos0 ≈ R·dv */
    float cov[W * H];
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            int c = x < HALF - 1 ? 0 : x > HALF ? 1 : -1;
            float *d = D + 4 * (y * W + x);
            cov[y * W + x] = c >= 0 ? 1.0f : 0.0f;
            d[0] = d[1] = d[2] = d[3] = 0.0f;
            if (c < 0) continue;
            int x0 = c == 0 ? 0 : HALF + 1;
            float lon = ((float)(x - x0) - (HALF - 2) * 0.5f) * du;   /* from the chart's centre */
            float lat = (H * 0.5f - 0.5f - (float)y) * dv;            /* v up: row 0 is the north */
            float k = c == 0 ? -K : K;                                /* squeeze, stretch */
            d[0] = k * R * cosf(lat) * lon;      /* arc length along the parallel */
            d[1] = k * R * lat;                  /* arc length along the meridian */
            d[2] = 0.05f * R * cosf(lat);        /* a bulge: s ignores the normal component */
            d[3] = 1.0f;
        }
    CHECK_EQ_INT(fl_sim_chart_ids(W, H, cov, chart), 2);
}

static float expected(int y, float k)
{
    float du = PI_F / (HALF - 1), dv = PI_F / H, lat = (H * 0.5f - 0.5f - (float)y) * dv;
    return k * (1.0f + cosf(lat) * du / dv) * 0.5f;
}

static void test_sign_and_size(float spacing)
{
    fl_wrinkle_cpu(W, H, chart, D, 1.0f / spacing, s_cpu);
    int wrong = 0, n = 0;
    double worst = 0;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            float id = chart[y * W + x], s = s_cpu[y * W + x];
            if (id <= 0) { CHECK(s == 0.0f); continue; }
            float want = expected(y, id == 1.0f ? K : -K);   /* chart 1 squeezed (s > 0), chart 2 stretched */
            n++;
            wrong += (s > 0) != (want > 0);
            double e = fabs(s - want) / fabs(want);
            if (e > worst) worst = e;
        }
    printf("  sphere R=%g, strain %g: %d texels, %d with the wrong sign, |s - expected|/|expected| max %.2g\n",
           (double)R, (double)K, n, wrong, worst);
    CHECK(n == 2 * (HALF - 1) * H);
    CHECK_EQ_INT(wrong, 0);
    CHECK(worst < 1e-4);
}

static void test_gl_matches_cpu(float spacing)
{
    GLuint dt = 0, ct = 0, st = 0;
    CHECK_STATUS(fl_gl_texture_2d(GL_RGBA32F, W, H, GL_RGBA, GL_FLOAT, D, 0, &dt), FL_OK);
    CHECK_STATUS(fl_gl_texture_2d(GL_R32F, W, H, GL_RED, GL_FLOAT, chart, 0, &ct), FL_OK);
    CHECK_STATUS(fl_gl_texture_2d(GL_R32F, W, H, GL_RED, GL_FLOAT, NULL, 0, &st), FL_OK);
    CHECK_STATUS(fl_wrinkle_gl(W, H, ct, dt, 1.0f / spacing, st), FL_OK);
    static float rgba[4 * W * H];
    CHECK_STATUS(fl_gl_read_rgba32f(st, W, H, rgba), FL_OK);
    double e = 0;
    for (int i = 0; i < W * H; i++) e = fmax(e, fabs(rgba[4 * i] - s_cpu[i]));
    printf("  GL vs CPU: max |s_gl - s_cpu| %.3g (k = %g)\n", e, (double)K);
    CHECK(e <= 1e-6);
    GLuint t[3] = {dt, ct, st};
    flgl.DeleteTextures(3, t);
}

int main(void)
{
    float spacing;
    make_maps(&spacing);
    test_sign_and_size(spacing);
    printf("%s test_sign_and_size\n", fl_test_failures ? "FAIL" : "ok  ");
    const int backends[2] = {FL_GL_OSMESA, FL_GL_EGL};
    for (int b = 0; b < 2; b++) {
        fl_gl_context *ctx = NULL;
        fl_status st = fl_gl_context_create(backends[b], 16, 16, &ctx);
        CHECK_STATUS(st, FL_OK);
        if (st) continue;
        printf("# %s\n", fl_gl_context_description(ctx));
        int f0 = fl_test_failures;
        test_gl_matches_cpu(spacing);
        printf("%s test_gl_matches_cpu\n", fl_test_failures == f0 ? "ok  " : "FAIL");
        fl_gl_context_destroy(ctx);
    }
    return FL_TEST_REPORT();
}
