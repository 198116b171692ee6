/* test_stages.c: every stage's GL pass against its CPU reference, under OSMesa and EGL, on
 * synthetic arrays and on ICT-FaceKit's real maps (build/test-data/ict.facepkg).
 * Relative error = max |GL − CPU| / max |CPU|; float targets must stay ≤ 1e-3 (RGBA16F
 * figures are printed separately, bounded by half precision, 2^-11 relative). */
#include "fl_test.h"
#include "fl_gl.h"

static unsigned rng = 12345u;
static float frand(float lo, float hi)
{
    rng = rng * 1664525u + 1013904223u;
    return lo + (hi - lo) * (float)(rng >> 8) / 16777216.0f;
}

static double rel_err(const float *a, const float *b, size_t n, int rgb_only)
{
    double m = 0, d = 0;
    for (size_t i = 0; i < n; i++) {
        if (rgb_only && i % 4 == 3) continue;
        double x = fabs((double)b[i]);
        if (x > m) m = x;
        double e = fabs((double)a[i] - (double)b[i]);
        if (e > d || e != e) d = e;
    }
    return m > 0 ? d / m : d;
}

static GLuint tex_rgba(GLenum fmt, int w, int h, const float *data)
{
    GLuint t = 0;
    fl_status st = fl_gl_texture_2d(fmt, w, h, GL_RGBA, GL_FLOAT, data, 0, &t);
    CHECK_STATUS(st, FL_OK);
    return t;
}

static GLuint maps_array(int w, int h, int n, const float *const *maps, GLenum fmt)
{
    GLuint t = 0;
    flgl.GenTextures(1, &t);
    flgl.BindTexture(GL_TEXTURE_2D_ARRAY, t);
    flgl.TexImage3D(GL_TEXTURE_2D_ARRAY, 0, (GLint)fmt, w, h, n, 0, GL_RGBA, GL_FLOAT, NULL);
    for (int i = 0; i < n; i++)
        flgl.TexSubImage3D(GL_TEXTURE_2D_ARRAY, 0, 0, 0, i, w, h, 1, GL_RGBA, GL_FLOAT, maps[i]);
    flgl.TexParameteri(GL_TEXTURE_2D_ARRAY, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
    flgl.TexParameteri(GL_TEXTURE_2D_ARRAY, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    flgl.BindTexture(GL_TEXTURE_2D_ARRAY, 0);
    CHECK_STATUS(fl_gl_check("maps array"), FL_OK);
    return t;
}

/* Compose n maps with weights through GL (float and half targets) and on the CPU. */
static void compare_compose(const char *what, int w, int h, int n, const float *const *maps, const int *regions,
                            const float *weights, GLenum map_fmt)
{
    size_t texels = (size_t)w * h;
    float *cpu = malloc(texels * 16), *gl = malloc(texels * 16);
    int *layers = malloc(sizeof(int) * (size_t)n);
    for (int i = 0; i < n; i++) layers[i] = i;
    fl_compose_cpu(w, h, n, maps, regions, weights, cpu);
    GLuint arr = maps_array(w, h, n, maps, map_fmt);
    GLenum targets[2] = {GL_RGBA32F, GL_RGBA16F};
    for (int k = 0; k < 2; k++) {
        GLuint out = tex_rgba(targets[k], w, h, NULL);
        CHECK_STATUS(fl_compose_gl(arr, w, h, n, layers, regions, weights, out), FL_OK);
        CHECK_STATUS(fl_gl_read_rgba32f(out, w, h, gl), FL_OK);
        double e = rel_err(gl, cpu, texels * 4, 0);
        printf("  compose %-28s %s target: rel err %.3g\n", what, k ? "RGBA16F" : "RGBA32F", e);
        CHECK_MSG(e <= (k ? 2e-3 : 1e-3), "%s: compose rel err %g", what, e);
        flgl.DeleteTextures(1, &out);
    }
    flgl.DeleteTextures(1, &arr);
    free(cpu), free(gl), free(layers);
}

static void test_compose_synthetic(void)
{
    enum { W = 64, H = 48, N = 40 };
    float *maps[N];
    int regions[4 * N];
    float weights[N];
    for (int i = 0; i < N; i++) {
        maps[i] = malloc(sizeof(float) * W * H * 4);
        for (int t = 0; t < W * H; t++) {
            maps[i][4 * t] = frand(-2, 2), maps[i][4 * t + 1] = frand(-2, 2), maps[i][4 * t + 2] = frand(-2, 2);
            maps[i][4 * t + 3] = frand(0, 1) < 0.2f ? 0.0f : frand(0, 1);
        }
        int x0 = (int)frand(0, W - 1), y0 = (int)frand(0, H - 1);
        regions[4 * i] = x0, regions[4 * i + 1] = y0;
        regions[4 * i + 2] = x0 + (int)frand(0, W - x0), regions[4 * i + 3] = y0 + (int)frand(0, H - y0);
        weights[i] = i % 7 == 0 ? 0.0f : frand(-1, 1.5f);
    }
    compare_compose("synthetic 40 maps", W, H, N, (const float *const *)maps, regions, weights, GL_RGBA32F);
    /* The region is honoured: a texel outside every region stays 0 and uncovered. */
    float *cpu = malloc(sizeof(float) * W * H * 4);
    int one[4] = {10, 5, 20, 9};
    float wt = 1.0f;
    for (int t = 0; t < W * H; t++) maps[0][4 * t + 3] = 1.0f;
    fl_compose_cpu(W, H, 1, (const float *const *)maps, one, &wt, cpu);
    CHECK(cpu[4 * (4 * W + 10) + 3] == 0.0f && cpu[4 * (4 * W + 10)] == 0.0f);
    CHECK(cpu[4 * (5 * W + 10) + 3] == 1.0f);
    CHECK_NEAR(cpu[4 * (9 * W + 20)], maps[0][4 * (9 * W + 20)], 0);
    CHECK(cpu[4 * (9 * W + 21) + 3] == 0.0f);
    /* An expression map is itself a deformation map: composing it alone at weight 1 gives it back. */
    float *E = malloc(sizeof(float) * W * H * 4), *again = malloc(sizeof(float) * W * H * 4);
    fl_compose_cpu(W, H, N, (const float *const *)maps, regions, weights, E);
    const float *layer[1] = {E};
    int full[4] = {0, 0, W - 1, H - 1};
    fl_compose_cpu(W, H, 1, layer, full, &wt, again);
    CHECK(memcmp(E, again, sizeof(float) * W * H * 4) == 0);
    free(E), free(again);
    free(cpu);
    for (int i = 0; i < N; i++) free(maps[i]);
}

static void test_interp(void)
{
    enum { W = 32, H = 32 };
    size_t n = (size_t)W * H * 4;
    float *keys[4], *cpu = malloc(n * 4), *gl = malloc(n * 4);
    GLuint kt[4];
    for (int k = 0; k < 4; k++) {
        keys[k] = malloc(n * 4);
        for (size_t i = 0; i < n; i++) keys[k][i] = i % 4 == 3 ? (frand(0, 1) > 0.3f) : frand(-3, 3);
        kt[k] = tex_rgba(GL_RGBA32F, W, H, keys[k]);
    }
    GLuint out = tex_rgba(GL_RGBA32F, W, H, NULL);
    const float times[4] = {0.0f, 0.5f, 1.25f, 2.0f};
    const fl_interp_mode modes[3] = {FL_INTERP_LINEAR, FL_INTERP_HERMITE, FL_INTERP_CATMULL_ROM};
    double worst = 0;
    for (int m = 0; m < 3; m++) {
        for (float t = 0.3f; t <= 1.5f; t += 0.17f) {
            float c[4];
            fl_interp_coefficients(modes[m], times, t, c);
            CHECK_NEAR(c[0] + c[1] + c[2] + c[3], 1.0, 1e-5);   /* a held expression stays held */
            fl_interp_cpu((size_t)W * H, (const float *const *)keys, c, cpu);
            CHECK_STATUS(fl_interp_gl(W, H, kt, c, out), FL_OK);
            CHECK_STATUS(fl_gl_read_rgba32f(out, W, H, gl), FL_OK);
            double e = rel_err(gl, cpu, n, 0);
            if (e > worst) worst = e;
        }
    }
    printf("  interp (3 modes, 8 times)             RGBA32F target: rel err %.3g\n", worst);
    CHECK(worst <= 1e-3);
    /* Endpoints and the smoothstep: hermite at s = 0.25 weighs K2 by 3s² − 2s³. */
    float c[4];
    fl_interp_coefficients(FL_INTERP_HERMITE, times, 0.5f + 0.25f * 0.75f, c);
    CHECK_NEAR(c[2], 3 * 0.0625 - 2 * 0.015625, 1e-6);
    fl_interp_coefficients(FL_INTERP_CATMULL_ROM, times, 0.5f, c);
    CHECK_NEAR(c[1], 1.0, 1e-6);
    fl_interp_coefficients(FL_INTERP_CATMULL_ROM, times, 1.25f, c);
    CHECK_NEAR(c[2], 1.0, 1e-6);
    /* Catmull-Rom reproduces a linear ramp in time exactly (keys K = t·X). */
    const float ramp_t[4] = {0, 1, 2, 3};
    fl_interp_coefficients(FL_INTERP_CATMULL_ROM, ramp_t, 1.4f, c);
    CHECK_NEAR(c[0] * 0 + c[1] * 1 + c[2] * 2 + c[3] * 3, 1.4, 1e-5);
    for (int k = 0; k < 4; k++) free(keys[k]), flgl.DeleteTextures(1, &kt[k]);
    flgl.DeleteTextures(1, &out);
    free(cpu), free(gl);
}

static void test_sim_gl(void)
{
    enum { W = 48, H = 40 };
    size_t n = (size_t)W * H * 4;
    float *cov = malloc(sizeof(float) * W * H), *ids = malloc(sizeof(float) * W * H);
    /* Two charts side by side with a gap, and a hole. */
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++)
            cov[y * W + x] = (x != 23 && x != 24 && !(x > 30 && x < 34 && y > 10 && y < 15)) ? 1.0f : 0.0f;
    CHECK_EQ_INT(fl_sim_chart_ids(W, H, cov, ids), 2);
    float *E = malloc(n * 4), *D = malloc(n * 4), *Dp = malloc(n * 4), *Dn = malloc(n * 4), *gl = malloc(n * 4);
    for (size_t i = 0; i < n; i++) {
        E[i] = i % 4 == 3 ? 1.0f : frand(-1, 1);
        D[i] = i % 4 == 3 ? 1.0f : E[i] + frand(-0.2f, 0.2f);
        Dp[i] = i % 4 == 3 ? 1.0f : D[i] + frand(-0.05f, 0.05f);
    }
    fl_sim_params p;
    fl_sim_default_params(&p);
    p.max_move = 0.05f;
    float h = 1.0f / 60.0f / (float)fl_sim_substeps(&p, 1.0f / 60.0f);
    GLuint tc = 0;
    CHECK_STATUS(fl_gl_texture_2d(GL_R32F, W, H, GL_RED, GL_FLOAT, ids, 0, &tc), FL_OK);
    GLuint tE = tex_rgba(GL_RGBA32F, W, H, E), tD = tex_rgba(GL_RGBA32F, W, H, D);
    GLuint tP = tex_rgba(GL_RGBA32F, W, H, Dp), tN = tex_rgba(GL_RGBA32F, W, H, NULL);
    /* 20 sub-steps each way, ping-ponging three textures / arrays. */
    for (int s = 0; s < 20; s++) {
        fl_sim_step_cpu(W, H, &p, h, ids, E, D, Dp, Dn);
        float *t = Dp; Dp = D; D = Dn; Dn = t;
        CHECK_STATUS(fl_sim_step_gl(W, H, &p, h, tc, tE, tD, tP, tN), FL_OK);
        GLuint g = tP; tP = tD; tD = tN; tN = g;
    }
    CHECK_STATUS(fl_gl_read_rgba32f(tD, W, H, gl), FL_OK);
    double e = rel_err(gl, D, n, 0);
    printf("  skin_sim 20 sub-steps, 2 charts       RGBA32F target: rel err %.3g\n", e);
    CHECK(e <= 1e-3);
    GLuint del[5] = {tc, tE, tD, tP, tN};
    flgl.DeleteTextures(5, del);
    free(cov), free(ids), free(E), free(D), free(Dp), free(Dn), free(gl);
}

/* ICT-FaceKit's real maps: compose GL vs CPU with every map active. */
static void test_compose_ict(void)
{
    char dir[1024];
    snprintf(dir, sizeof dir, "%s/ict.facepkg", fl_test_data());
    fl_package *pkg = NULL;
    fl_status st = fl_package_load(dir, &pkg);
    if (st) {
        if (fl_test_ci()) CHECK_STATUS(st, FL_OK);
        else SKIP("%s: %s", dir, fl_last_error());
        return;
    }
    int w, h, n = fl_package_map_count(pkg);
    fl_package_map_size(pkg, &w, &h);
    const float **maps = malloc(sizeof *maps * (size_t)n);
    int *regions = malloc(sizeof(int) * 4 * (size_t)n);
    float *weights = malloc(sizeof(float) * (size_t)n);
    for (int i = 0; i < n; i++) {
        fl_map_info info;
        fl_package_map_info(pkg, i, &info);
        maps[i] = fl_package_map_pixels(pkg, i);
        memcpy(regions + 4 * i, info.region, sizeof info.region);
        weights[i] = frand(0, 1);
    }
    char what[64];
    snprintf(what, sizeof what, "ICT %d maps %dx%d", n, w, h);
    compare_compose(what, w, h, n, maps, regions, weights,
                    fl_package_map_is_half(pkg) ? GL_RGBA16F : GL_RGBA32F);
    /* Interpolation and simulation on real expression maps: four keys from random weights. */
    size_t texels = (size_t)w * h;
    float *keys[4], *cpu = malloc(texels * 16), *gl = malloc(texels * 16);
    GLuint kt[4];
    for (int k = 0; k < 4; k++) {
        for (int i = 0; i < n; i++) weights[i] = frand(0, 1) < 0.3f ? frand(0, 1) : 0.0f;
        keys[k] = malloc(texels * 16);
        fl_compose_cpu(w, h, n, maps, regions, weights, keys[k]);
        kt[k] = tex_rgba(GL_RGBA32F, w, h, keys[k]);
    }
    GLuint out = tex_rgba(GL_RGBA32F, w, h, NULL);
    const float times[4] = {0.0f, 0.4f, 0.9f, 1.5f};
    const fl_interp_mode modes[3] = {FL_INTERP_LINEAR, FL_INTERP_HERMITE, FL_INTERP_CATMULL_ROM};
    double worst = 0;
    for (int m = 0; m < 3; m++) {
        float c[4];
        fl_interp_coefficients(modes[m], times, 0.63f, c);
        fl_interp_cpu(texels, (const float *const *)keys, c, cpu);
        CHECK_STATUS(fl_interp_gl(w, h, kt, c, out), FL_OK);
        CHECK_STATUS(fl_gl_read_rgba32f(out, w, h, gl), FL_OK);
        worst = fmax(worst, rel_err(gl, cpu, texels * 4, 0));
    }
    printf("  interp %-29s RGBA32F target: rel err %.3g\n", what, worst);
    CHECK(worst <= 1e-3);
    /* skin sim: D starts on key 0, E = key 1; charts from every map's coverage */
    float *cov = calloc(texels, 4), *ids = malloc(texels * 4);
    for (int i = 0; i < n; i++)
        for (size_t t = 0; t < texels; t++) if (maps[i][4 * t + 3] > 0) cov[t] = 1;
    int charts = fl_sim_chart_ids(w, h, cov, ids);
    CHECK(charts > 0);
    fl_sim_params p;
    fl_sim_default_params(&p);
    p.max_move = 0.02f;
    GLuint tc = 0;
    CHECK_STATUS(fl_gl_texture_2d(GL_R32F, w, h, GL_RED, GL_FLOAT, ids, 0, &tc), FL_OK);
    float *D = malloc(texels * 16), *Dp = malloc(texels * 16), *Dn = malloc(texels * 16);
    memcpy(D, keys[0], texels * 16), memcpy(Dp, keys[0], texels * 16);
    GLuint tD = tex_rgba(GL_RGBA32F, w, h, D), tP = tex_rgba(GL_RGBA32F, w, h, D), tN = out;
    for (int st = 0; st < 4; st++) {
        fl_sim_step_cpu(w, h, &p, 1.0f / 60, ids, keys[1], D, Dp, Dn);
        float *t = Dp; Dp = D; D = Dn; Dn = t;
        CHECK_STATUS(fl_sim_step_gl(w, h, &p, 1.0f / 60, tc, kt[1], tD, tP, tN), FL_OK);
        GLuint g = tP; tP = tD; tD = tN; tN = g;
    }
    CHECK_STATUS(fl_gl_read_rgba32f(tD, w, h, gl), FL_OK);
    double e = rel_err(gl, D, texels * 4, 0);
    printf("  skin_sim %-27s RGBA32F target: rel err %.3g (%d charts, 4 sub-steps)\n", what, e, charts);
    CHECK(e <= 1e-3);
    GLuint del[4] = {tc, tD, tP, tN};
    flgl.DeleteTextures(4, del);
    flgl.DeleteTextures(4, kt);
    for (int k = 0; k < 4; k++) free(keys[k]);
    free(cpu), free(gl), free(cov), free(ids), free(D), free(Dp), free(Dn);
    free(maps), free(regions), free(weights);
    fl_package_free(pkg);
}

int main(void)
{
    const int backends[2] = {FL_GL_OSMESA, FL_GL_EGL};
    const char *names[2] = {"OSMesa", "EGL"};
    for (int b = 0; b < 2; b++) {
        fl_gl_context *ctx = NULL;
        fl_status st = fl_gl_context_create(backends[b], 16, 16, &ctx);
        CHECK_STATUS(st, FL_OK);
        if (st) continue;
        printf("# %s (%s)\n", names[b], fl_gl_context_description(ctx));
        RUN(test_compose_synthetic);
        RUN(test_interp);
        RUN(test_sim_gl);
        RUN(test_compose_ict);
        fl_gl_context_destroy(ctx);
    }
    return FL_TEST_REPORT();
}
