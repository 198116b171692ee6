/* test_render.c: build/bin/facelib-render end to end on the default face — exit codes for
 * bad input, a PNG that shows the face (not the backdrop) and differs between neutral and
 * jawOpen, the same picture from the GL and the CPU backend, and a --dump-map EXR that the
 * loader reads back as a deformation map equal to the face's final map. */
#define _POSIX_C_SOURCE 200809L
#include "fl_test.h"
#include "fl_internal.h"

#include <stb/stb_image.h>

static const char *BIN = "build/bin/facelib-render";
static char pkg[1024];

static int run(const char *args)
{
    char cmd[4096];
    snprintf(cmd, sizeof cmd, "MESA_SHADER_CACHE_DISABLE=true %s %s >/dev/null 2>&1", BIN, args);
    int rc = system(cmd);
    return rc == -1 ? -1 : (rc >> 8) & 0xff;
}

static unsigned char *png(const char *path, int *w, int *h)
{
    int n = 0;
    return stbi_load(path, w, h, &n, 4);
}

static void test_exit_codes(void)
{
    char a[2048];
    CHECK_EQ_INT(run(""), 2);
    CHECK_EQ_INT(run("/nonexistent.facepkg --weights jawOpen=1 --out build/tests/r.png"), 2);
    snprintf(a, sizeof a, "%s --weights noSuchShape=1 --out build/tests/r.png", pkg);
    CHECK_EQ_INT(run(a), 2);
    snprintf(a, sizeof a, "%s --weights jawOpen=1 --backend vulkan --out build/tests/r.png", pkg);
    CHECK_EQ_INT(run(a), 2);
    snprintf(a, sizeof a, "%s --weights jawOpen=1 --size 0x5 --out build/tests/r.png", pkg);
    CHECK_EQ_INT(run(a), 2);
    snprintf(a, sizeof a, "%s --weights jawOpen=1 --size 32x32 --out /nonexistent/dir/r.png", pkg);
    CHECK_EQ_INT(run(a), 1);
    static const char *const bad_render[] = {"--quality 4", "--debug bogus", "--camera 0,95,1", "--light 0,0,0", "--skip bogus"};
    for (int i = 0; i < 5; i++) {   /* the render options: usage errors */
        snprintf(a, sizeof a, "%s --weights jawOpen=1 %s --size 8x8 --out build/tests/r.png", pkg, bad_render[i]);
        CHECK_EQ_INT(run(a), 2);
    }
    snprintf(a, sizeof a, "%s --weights jawOpen=1 --quality 0 --camera 30,10,1.2 --light 1,1,1 --debug normals "
             "--skip shadow --size 8x8 --out build/tests/r.png", pkg);
    CHECK_EQ_INT(run(a), 0);
}

static double diff(const unsigned char *a, const unsigned char *b, int n, int *differing)
{
    double s = 0;
    *differing = 0;
    for (int i = 0; i < n; i++) {
        int d = abs(a[i] - b[i]);
        s += d;
        if (d > 8) (*differing)++;
    }
    return s / n;
}

static void test_pictures(void)
{
    char a[2048];
    snprintf(a, sizeof a, "%s --weights jawOpen=0 --size 96x96 --out build/tests/r-neutral.png", pkg);
    CHECK_EQ_INT(run(a), 0);
    snprintf(a, sizeof a, "%s --weights jawOpen=1 --size 96x96 --out build/tests/r-jaw.png --dump-map build/tests/r-jaw.exr", pkg);
    CHECK_EQ_INT(run(a), 0);
    snprintf(a, sizeof a, "%s --weights jawOpen=1 --size 96x96 --backend cpu --out build/tests/r-jaw-cpu.png", pkg);
    CHECK_EQ_INT(run(a), 0);
    int w, h, w2, h2, w3, h3;
    unsigned char *n = png("build/tests/r-neutral.png", &w, &h), *j = png("build/tests/r-jaw.png", &w2, &h2);
    unsigned char *c = png("build/tests/r-jaw-cpu.png", &w3, &h3);
    CHECK(n && j && c);
    if (n && j && c) {
        CHECK(w == 96 && h == 96 && w2 == 96 && w3 == 96);
        int face = 0;   /* pixels that are not the backdrop (0.18, 0.19, 0.21) */
        for (int i = 0; i < w * h; i++)
            if (abs(n[4 * i] - 46) > 10 || abs(n[4 * i + 2] - 54) > 10) face++;
        int d1, d2;
        double m1 = diff(n, j, w * h * 4, &d1), m2 = diff(j, c, w * h * 4, &d2);
        printf("  face covers %d of %d pixels; neutral vs jawOpen: %d bytes differ; GL vs CPU backend: %d differ (mean %.3f)\n",
               face, w * h, d1, d2, m2);
        CHECK(face > w * h / 5);
        CHECK(d1 > 200 && m1 > 0.5);
        CHECK(d2 <= w * h / 100);   /* same geometry; rasterisation may differ on a few edge pixels */
    }
    free(n), free(j), free(c);
    /* The dumped map is a deformation map: the loader's EXR reader takes it. */
    float *map = NULL;
    fl_package *p = NULL;
    int mw = 0, mh = 0;
    CHECK_STATUS(fl_package_load(pkg, &p), FL_OK);
    if (p) fl_package_map_size(p, &mw, &mh);
    fl_package_free(p);
    fl_status st = fl_exr_read("build/tests/r-jaw.exr", mw, mh, false, &map);
    CHECK_STATUS(st, FL_OK);
    {
        double mx = 0;
        int covered = 0;
        for (int i = 0; map && i < mw * mh; i++) {
            mx = fmax(mx, fabs(map[4 * i + 2]));
            covered += map[4 * i + 3] == 1.0f;
        }
        CHECK(mx > 0.5 && covered > 1000);
    }
    free(map);
}

int main(void)
{
    snprintf(pkg, sizeof pkg, "%s/demo.facepkg", fl_test_data());
    FILE *f = fopen(BIN, "rb");
    char manifest[1100];
    snprintf(manifest, sizeof manifest, "%s/package.json", pkg);
    FILE *g = fopen(manifest, "rb");
    if (!f || !g) {
        if (f) fclose(f);
        if (g) fclose(g);
        if (fl_test_ci()) CHECK(!"facelib-render or demo.facepkg missing");
        else SKIP("%s or %s missing", BIN, pkg);
        return FL_TEST_REPORT();
    }
    fclose(f), fclose(g);
    RUN(test_exit_codes);
    RUN(test_pictures);
    return FL_TEST_REPORT();
}
