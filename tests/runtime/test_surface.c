/* test_surface.c: the shading surface. A tangent-space normal map painted on TEXCOORD_0
 * renders the same through a TEXCOORD_0 package and an atlas package of the same model
 * (nm-uv0 / nm-atlas.facepkg from make_normal_map_packages.py), although the atlas
 * package's TANGENT follows TEXCOORD_1 (checked: it is far from the TEXCOORD_0 frame, so
 * using it would turn the ridges); the normal map visibly changes the picture (quality 1 vs 0); and the GL
 * and CPU backends draw the same normal-mapped picture. */
#include "fl_test.h"
#include "facelib.h"

enum { S = 128 };

static fl_package *load(const char *name)
{
    char dir[1024];
    snprintf(dir, sizeof dir, "%s/nm/%s", fl_test_data(), name);
    fl_package *pkg = NULL;
    fl_status st = fl_package_load(dir, &pkg);
    CHECK_STATUS(st, FL_OK);
    return st ? NULL : pkg;
}

/* Render pkg (bulge weight w) at S×S into rgba; the view frames lod 0 from the front. */
static void render(fl_gl_context *ctx, fl_package *pkg, const fl_face_options *opt, int quality, float w, uint8_t *rgba)
{
    fl_face *f = NULL;
    CHECK_STATUS(fl_face_create(pkg, opt, &f), FL_OK);
    if (!f) return;
    fl_render_options ro;
    fl_render_default_options(&ro);
    ro.quality = quality;   /* 1: colour + normals + normal map and wrinkles; 0: without the maps */
    CHECK_STATUS(fl_face_set_render(f, &ro), FL_OK);
    CHECK_STATUS(fl_face_set_weight(f, "bulge", w), FL_OK);
    CHECK_STATUS(fl_face_update(f, 0), FL_OK);
    fl_view view;
    fl_face_view_default(f, S, S, 0.0f, &view);
    CHECK_STATUS(fl_gl_context_bind_target(ctx), FL_OK);
    fl_gl_clear(0, 0, 0);
    CHECK_STATUS(fl_face_draw(f, &view), FL_OK);
    CHECK_STATUS(fl_gl_context_read_rgba(ctx, rgba), FL_OK);
    fl_face_destroy(f);
}

/* mean |a − b| over the pixels either picture covers (grey levels), and their count */
static double mean_diff(const uint8_t *a, const uint8_t *b, int *covered)
{
    double s = 0;
    *covered = 0;
    for (int i = 0; i < S * S; i++) {
        const uint8_t *p = a + 4 * i, *q = b + 4 * i;
        if (!(p[0] | p[1] | p[2]) && !(q[0] | q[1] | q[2])) continue;
        for (int c = 0; c < 3; c++) s += abs(p[c] - q[c]);
        (*covered)++;
    }
    return *covered ? s / (3.0 * *covered) : 0;
}

static double frame_angle(const fl_package *pkg)   /* mean angle between TANGENT and the TEXCOORD_0 frame */
{
    fl_mesh_view m;
    if (fl_package_lod(pkg, 0, &m)) return 0;
    double s = 0;
    for (uint32_t v = 0; v < m.vertex_count; v++) {
        const float *a = m.tangents + 4 * v, *b = m.tangents_uv0 + 4 * v;
        double d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        s += acos(fmax(-1.0, fmin(1.0, d))) * 57.29577951308232;
    }
    return s / m.vertex_count;
}

static void test_atlas_matches_uv0(fl_gl_context *ctx)
{
    fl_package *p0 = load("nm-uv0.facepkg"), *p1 = load("nm-atlas.facepkg");
    if (!p0 || !p1) { fl_package_free(p0), fl_package_free(p1); return; }
    double a0 = frame_angle(p0), a1 = frame_angle(p1);
    printf("  TANGENT vs the TEXCOORD_0 frame: %.1f deg (TEXCOORD_0 package), %.1f deg (atlas package)\n", a0, a1);
    CHECK(a0 < 0.5);
    CHECK(a1 > 20.0);   /* the atlas frame is not the normal map's: the test below can fail */
    static uint8_t r0[4 * S * S], r1[4 * S * S], flat[4 * S * S], cpu[4 * S * S];
    fl_face_options opt = {0}, cpu_opt = {0};
    opt.keep_pixels = cpu_opt.keep_pixels = 1;
    cpu_opt.cpu = 1;
    for (int k = 0; k < 2; k++) {
        float w = k ? 1.0f : 0.0f;
        render(ctx, p0, &opt, 1, w, r0);
        render(ctx, p1, &opt, 1, w, r1);
        render(ctx, p1, &opt, 0, w, flat);
        render(ctx, p1, &cpu_opt, 1, w, cpu);
        int n01, nf, nc;
        double d01 = mean_diff(r0, r1, &n01), df = mean_diff(r1, flat, &nf), dc = mean_diff(r1, cpu, &nc);
        printf("  bulge %.0f: mean |uv0 - atlas| %.2f grey levels over %d px; normal map on vs off %.2f; GL vs CPU %.3f\n",
               (double)w, d01, n01, df, dc);
        CHECK(n01 > S * S / 4);
        CHECK(df > 3.0);            /* the ridges show */
        CHECK(d01 < df / 5.0);      /* both packages show the same ridges */
        CHECK(d01 < 2.0);
        CHECK(dc < 0.5);
    }
    fl_package_free(p0), fl_package_free(p1);
}

int main(void)
{
    fl_gl_context *ctx = NULL;
    fl_status st = fl_gl_context_create(FL_GL_OSMESA, S, S, &ctx);
    CHECK_STATUS(st, FL_OK);
    if (st) return FL_TEST_REPORT();

    {
        int f0 = fl_test_failures;
        test_atlas_matches_uv0(ctx);
        printf("%s test_atlas_matches_uv0\n", fl_test_failures == f0 ? "ok  " : "FAIL");
    }
    fl_gl_context_destroy(ctx);
    return FL_TEST_REPORT();
}
