/* test_golden.c: small fixed-size renders of the default face (build/test-data/demo.facepkg)
 * at every quality level, with an expression and two debug views, against the PNGs in
 * tests/runtime/golden/ by PSNR (≥ 40 dB over RGB: llvmpipe is deterministic, so a real
 * change in a pass shows as a drop far below that).
 *
 * After an intended change in the picture, regenerate them and look at them:
 *   make build/tests/test_golden && FL_GOLDEN_UPDATE=1 build/tests/test_golden
 * (then `git diff --stat tests/runtime/golden` and view the PNGs before committing). */
#include "fl_test.h"
#include "facelib.h"
#include "fl_pass.h"   /* fl_visible_set_cpu_raster */

#include <stb/stb_image.h>
#include <stb/stb_image_write.h>

#define GOLDEN_DIR "tests/runtime/golden"
#define GOLDEN_PSNR 40.0
#define CPU_PATH_PSNR 80.0   /* the CPU path vs the GL path, same case (measured: identical or 95 dB) */
/* the C irradiance vs llvmpipe's, of the largest value: float rounding, but in the shadow's penumbra
 * the VSM variance m₂ − μ² cancels and amplifies it (ICT Medium: max 1.3-3.9e-3 there; this face 1.5e-5) */
#define IRR_C_MAX 1e-2
#define IRR_C_MEAN 1e-5
#define IRR_C_STRETCH 1e-4   /* (ICT 2e-6, LPS 1.1e-5, this face 5.7e-6) */
enum { W = 128, H = 128 };

typedef struct golden_case {
    const char *name, *weights;
    int quality;
    fl_debug_view debug;
} golden_case;

static const golden_case cases[] = {
    {"demo-q0", "", 0, FL_DEBUG_NONE},
    {"demo-q1", "", 1, FL_DEBUG_NONE},
    {"demo-q2", "", 2, FL_DEBUG_NONE},
    {"demo-q3", "", 3, FL_DEBUG_NONE},
    {"demo-q3-jawOpen", "jawOpen=0.8", 3, FL_DEBUG_NONE},
    {"demo-shadow", "jawOpen=0.8", 3, FL_DEBUG_SHADOW},
    {"demo-irradiance", "", 3, FL_DEBUG_IRRADIANCE},
};

static double psnr(const uint8_t *a, const uint8_t *b, int n)
{
    double se = 0;
    for (int i = 0; i < n; i++)
        if (i % 4 != 3) se += (double)(a[i] - b[i]) * (a[i] - b[i]);
    double mse = se / (n / 4 * 3);
    return mse == 0 ? 1e9 : 10.0 * log10(255.0 * 255.0 / mse);
}

/* Render case g with face into px (W×H RGBA, row 0 on top). */
static void render_case(fl_face *face, fl_gl_context *ctx, const golden_case *g, float *w, uint8_t *px)
{
    int n = fl_face_weight_count(face);
    memset(w, 0, sizeof(float) * (size_t)n);
    CHECK_STATUS(fl_face_parse_weights(face, g->weights, w), FL_OK);
    CHECK_STATUS(fl_face_set_weights(face, w), FL_OK);
    fl_render_options ro;
    fl_render_default_options(&ro);
    ro.quality = g->quality, ro.debug = g->debug, ro.shadow_size = 256, ro.texture_size = 256;
    CHECK_STATUS(fl_face_set_render(face, &ro), FL_OK);
    CHECK_STATUS(fl_face_update(face, 0.0f), FL_OK);
    fl_view view;
    fl_face_view_default(face, W, H, 15.0f, &view);
    CHECK_STATUS(fl_gl_context_bind_target(ctx), FL_OK);
    fl_gl_clear(0.18f, 0.19f, 0.21f);
    CHECK_STATUS(fl_face_draw(face, &view), FL_OK);
    CHECK_STATUS(fl_gl_context_read_rgba(ctx, px), FL_OK);
}

/* The CPU path composes through a visibility buffer (fl_pass_visible.c) and interpolates the
 * triangles itself: every case as the GL path's forward composition drew it, to float rounding. */
static void check_cpu_path(fl_package *pkg, fl_gl_context *ctx, float *w, uint8_t *const gl[], uint8_t *px)
{
    fl_face_options opt = {0};
    opt.cpu = 1, opt.keep_pixels = 1;
    fl_face *face = NULL;
    CHECK_STATUS(fl_face_create(pkg, &opt, &face), FL_OK);
    if (!face) return;
    fl_face_set_parts(face, 0);
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        if (!gl[c]) continue;
        render_case(face, ctx, &cases[c], w, px);
        double p = psnr(px, gl[c], W * H * 4);
        if (p >= 1e9) printf("  %-18s CPU path identical to GL\n", cases[c].name);
        else printf("  %-18s CPU path vs GL: PSNR %.1f dB\n", cases[c].name, p);
        CHECK_MSG(p >= CPU_PATH_PSNR, "%s: CPU path vs GL PSNR %.1f dB < %.0f", cases[c].name, p, CPU_PATH_PSNR);
    }
    /* under llvmpipe the CPU path's irradiance is computed in C (fl_irradiance_cpu.c): against the
     * GL's draw of the same frame (light off the camera, jaw open: shadowed texels) */
    for (int plain = 0; plain < 2; plain++) {   /* its SIMD lanes (where the CPU has them), its plain C loop */
        int was = fl_irradiance_set_cpu(2), was_plain = fl_irradiance_set_plain(plain);
        render_case(face, ctx, &cases[4 + plain], w, px);   /* (another debug view: not the irradiance kept) */
        fl_irradiance_set_cpu(was), fl_irradiance_set_plain(was_plain);
        fl_irr_compare c = fl_irradiance_compared();
        printf("  irradiance in C%s vs GL: %d texels, |d| of the max: irradiance max %.2e mean %.2e, stretch max %.2e; %d charts differ\n",
               plain ? " (plain)" : "", c.texels, c.irradiance, c.irradiance_mean, c.stretch, c.other);
        if (fl_pass_cpu_blurs())
            CHECK_MSG(c.texels > 1000 && c.irradiance < IRR_C_MAX && c.irradiance_mean < IRR_C_MEAN && c.stretch < IRR_C_STRETCH && c.other == 0,
                      "C irradiance: %d texels, %.2e, %.2e, %.2e, %d", c.texels, c.irradiance, c.irradiance_mean, c.stretch, c.other);
    }
    fl_face_destroy(face);
}

/* Under llvmpipe the CPU path draws its visibility buffer on the CPU (fl_visible_raster.c, by
 * llvmpipe's own rules): the same pictures as with the GL drawing it, parts on (their depth test
 * reads its depth), turned, near (the face across the viewport's sides) and with the jaw open; drawn
 * again with nothing moved, the buffer it keeps gives the same picture. */
static void check_cpu_raster(fl_package *pkg, fl_gl_context *ctx, float *w, uint8_t *px)
{
    fl_face_options opt = {0};
    opt.cpu = 1;
    fl_face *face = NULL;
    CHECK_STATUS(fl_face_create(pkg, &opt, &face), FL_OK);
    uint8_t *ref = malloc(W * H * 4), *again_px = malloc(W * H * 4);
    fl_stats before;
    fl_face_stats(face, &before);
    static const struct { float yaw, pitch, distance; const char *weights; } views[] = {
        {0.0f, 0.0f, 0.0f, ""}, {35.0f, 15.0f, 0.0f, "jawOpen=0.8"}, {-60.0f, -10.0f, 0.45f, "mouthSmile_L=1"}, {170.0f, 5.0f, 0.0f, ""}};
    for (size_t i = 0; face && ref && again_px && i < sizeof views / sizeof views[0]; i++) {
        int n = fl_face_weight_count(face);
        memset(w, 0, sizeof(float) * (size_t)n);
        CHECK_STATUS(fl_face_parse_weights(face, views[i].weights, w), FL_OK);
        CHECK_STATUS(fl_face_set_weights(face, w), FL_OK);
        fl_render_options ro;
        fl_render_default_options(&ro);
        ro.quality = 0;
        CHECK_STATUS(fl_face_set_render(face, &ro), FL_OK);
        CHECK_STATUS(fl_face_update(face, 0.0f), FL_OK);
        fl_view view;
        fl_view_orbit(pkg, W, H, views[i].yaw, views[i].pitch, views[i].distance, NULL, &view);
        int differ = 0, again = 0, plain = 0, avx2 = 0, on_cpu = 0;
        /* GL, CPU, CPU again (nothing moved: the buffer kept), CPU with the plain C rows (no SIMD),
         * CPU with the AVX2 rows (where the widest are AVX-512's) */
        for (int pass = 0; pass < 5; pass++) {
            fl_visible_set_cpu_raster(pass > 0);
            fl_raster_set_scalar(pass < 3 ? 0 : pass - 2);
            CHECK_STATUS(fl_gl_context_bind_target(ctx), FL_OK);
            fl_gl_clear(0.18f, 0.19f, 0.21f);
            CHECK_STATUS(fl_face_draw(face, &view), FL_OK);
            CHECK_STATUS(fl_gl_context_read_rgba(ctx, pass == 0 ? ref : pass == 1 ? px : again_px), FL_OK);
            if (pass == 1) on_cpu = fl_visible_set_cpu_raster(1);
            if (pass >= 2)
                for (int k = 0; k < W * H; k++) *(pass == 2 ? &again : pass == 3 ? &plain : &avx2) += memcmp(px + 4 * k, again_px + 4 * k, 3) != 0;
        }
        fl_raster_set_scalar(0);
        CHECK_MSG(on_cpu == 1, "view %zu: the CPU drew %d visibility buffers, not 1", i, on_cpu);
        for (int k = 0; k < W * H; k++) differ += memcmp(px + 4 * k, ref + 4 * k, 3) != 0;
        CHECK_MSG(again == 0, "view %zu: drawn again, %d pixels differ", i, again);
        CHECK_MSG(plain == 0, "view %zu: plain C rows vs SIMD, %d pixels differ", i, plain);
        CHECK_MSG(avx2 == 0, "view %zu: AVX2 rows vs the widest, %d pixels differ", i, avx2);
        printf("  view %zu (yaw %.0f, pitch %.0f%s): CPU-drawn visibility buffer vs GL-drawn: %d pixels differ\n", i,
               views[i].yaw, views[i].pitch, views[i].distance > 0 ? ", near" : "", differ);
        CHECK_MSG(differ == 0, "view %zu: %d pixels differ", i, differ);
    }
    fl_stats after;   /* the raster's buffers are the face's system memory too: ids + depth, per triangle, per vertex */
    fl_face_stats(face, &after);
    CHECK_MSG(after.cpu_bytes >= before.cpu_bytes + (size_t)W * H * 8, "cpu_bytes %zu -> %zu: the raster's buffers not counted",
              before.cpu_bytes, after.cpu_bytes);
    free(ref), free(again_px);
    fl_face_destroy(face);
}

/* The shadow map is kept while the light, the displaced vertices and the parts stay, the
 * irradiance while those, the camera and the final map do, and the scatter's sum while its
 * irradiance and stretch do (CPU path, fl_pass_shadow.c, fl_pass_irradiance.c, fl_pass_scatter.c):
 * drawn again unchanged, then with the light moved, the expression changed, the gaze turned and
 * the camera moved under the same light (only the irradiance and the picture change; each changes
 * the picture), each picture equals a new face's drawing of the same. The new face's shadow map has
 * its face drawn by the GL (fl_shadow_set_cpu_raster(0)), the kept face's by the CPU raster where the
 * GL is llvmpipe: the same pictures, the parts (teeth, eyes) drawn on the CPU's depths included. */
static void check_shadow_kept(fl_package *pkg, fl_gl_context *ctx, float *w, uint8_t *px)
{
    fl_face_options opt = {0};
    opt.cpu = 1, opt.keep_pixels = 1;
    fl_face *face = NULL, *fresh = NULL;
    uint8_t *first = malloc(W * H * 4), *ref = malloc(W * H * 4);
    static const char *const weights[] = {"jawOpen=0.6", "jawOpen=0.6", "jawOpen=0.6", "mouthSmile_L=1", "mouthSmile_L=1", "mouthSmile_L=1"};
    fl_view view;
    int cpu_shadows = 0;
    for (int step = 0; step < 6 && first && ref; step++) {
        for (int k = 0; k < 2; k++) {   /* k = 0: the face drawn each step; 1: a new one */
            int n_cpu = fl_shadow_set_cpu_raster(!k);
            if (k) cpu_shadows += n_cpu;
            fl_face **f = k ? &fresh : &face;
            if (!*f) CHECK_STATUS(fl_face_create(pkg, &opt, f), FL_OK);
            if (!*f) continue;
            int n = fl_face_weight_count(*f);
            memset(w, 0, sizeof(float) * (size_t)n);
            CHECK_STATUS(fl_face_parse_weights(*f, weights[step], w), FL_OK);
            CHECK_STATUS(fl_face_set_weights(*f, w), FL_OK);
            CHECK_STATUS(fl_face_set_gaze(*f, -1, step >= 4 ? 20.0f : 0.0f, 0.0f), FL_OK);
            fl_render_options ro;
            fl_render_default_options(&ro);
            ro.quality = 3, ro.shadow_size = 256;   /* the shadow map and the scatter's sum both kept */
            CHECK_STATUS(fl_face_set_render(*f, &ro), FL_OK);
            CHECK_STATUS(fl_face_update(*f, 0.0f), FL_OK);
            const float light[3] = {step >= 2 ? 0.6f : -0.5f, 0.6f, 0.6f};
            fl_view_orbit(pkg, W, H, 10.0f, 5.0f, 0.0f, light, &view);
            if (step == 5) {   /* the camera turned, the key light where it was in the face's space */
                fl_view turned;
                fl_view_orbit(pkg, W, H, 25.0f, 0.0f, 0.0f, light, &turned);
                memcpy(turned.light, view.light, sizeof view.light), view = turned;
            }
            CHECK_STATUS(fl_gl_context_bind_target(ctx), FL_OK);
            fl_gl_clear(0.18f, 0.19f, 0.21f);
            CHECK_STATUS(fl_face_draw(*f, &view), FL_OK);
            CHECK_STATUS(fl_gl_context_read_rgba(ctx, k ? ref : px), FL_OK);
            if (k) fl_face_destroy(fresh), fresh = NULL;
        }
        int differ = 0, moved = 0;
        for (int i = 0; i < W * H; i++) differ += memcmp(px + 4 * i, ref + 4 * i, 3) != 0, moved += memcmp(px + 4 * i, first + 4 * i, 3) != 0;
        if (step == 0) moved = 0;
        memcpy(first, px, W * H * 4);
        printf("  shadow, irradiance + scatter kept, step %d: %d pixels differ from a new face's (%d from the last step)\n", step, differ, moved);
        CHECK_MSG(differ == 0, "shadow kept, step %d: %d pixels differ", step, differ);
        CHECK_MSG(step < 2 || moved > 0, "shadow kept, step %d: the change did not change the picture", step);
    }
    fl_shadow_set_cpu_raster(1);
    /* drawn at steps 0 (new), 2 (light), 3 (expression), 4 (gaze: the parts moved); kept at 1 and 5 */
    printf("  shadow map's face drawn on the CPU %d times (GL-drawn for the new faces)\n", cpu_shadows);
    CHECK_MSG(!fl_pass_cpu_blurs() || cpu_shadows == 4, "the CPU drew %d shadow maps, not 4", cpu_shadows);
    free(first), free(ref);
    fl_face_destroy(face);
}

/* A face at rest is shaded once and then its picture copied (fl_pass_visible.c), with its vertices
 * and wrinkle factor kept (fl_face.c, fl_pass_surface.c): through time steps with the skin moving,
 * draws at rest, a new light, camera and weight, the same weights set again, each picture equals a face's shaded every draw
 * (fl_visible_set_keep(0)), the moving skin changes it, and the draws at rest copied it. */
static void check_rest_kept(fl_package *pkg, fl_gl_context *ctx, float *w, uint8_t *px)
{
    fl_face_options opt = {0};
    opt.cpu = 1, opt.simulate = 1, opt.keep_pixels = 1;
    fl_face *face[2] = {NULL, NULL};
    uint8_t *ref = malloc(W * H * 4), *last = malloc(W * H * 4);
    for (int k = 0; k < 2; k++) CHECK_STATUS(fl_face_create(pkg, &opt, &face[k]), FL_OK);
    /* per frame: dt, the expression set (the same again: nothing new), the light, the camera */
    static const struct { float dt; const char *weights; int light, camera; } frames[] = {
        {1.0f / 60, "", 0, 0}, {1.0f / 60, "jawOpen=0.8", 0, 0}, {1.0f / 60, NULL, 0, 0}, {0, NULL, 0, 0}, {0, NULL, 0, 0},
        {0, NULL, 1, 0}, {0, NULL, 1, 0}, {0, NULL, 1, 0}, {0, NULL, 1, 1}, {0, NULL, 1, 1}, {0, NULL, 1, 1},
        {0, "mouthSmile_L=1", 1, 1}, {0, "mouthSmile_L=1", 1, 1}, {0, "mouthSmile_L=1", 1, 1}, {1.0f / 60, NULL, 1, 1}};
    int copied = 0;
    const char *held = "";
    fl_visible_set_keep(1);
    for (size_t f = 0; f < sizeof frames / sizeof frames[0] && face[0] && face[1] && ref && last; f++) {
        int differ = 0, moved = 0;
        for (int k = 1; k >= 0; k--) {   /* k = 1: shaded every draw (the reference); 0: kept at rest */
            copied += fl_visible_set_keep(!k);
            if (frames[f].weights) {
                int n = fl_face_weight_count(face[k]);
                memset(w, 0, sizeof(float) * (size_t)n);
                CHECK_STATUS(fl_face_parse_weights(face[k], frames[f].weights, w), FL_OK);
                CHECK_STATUS(fl_face_set_weights(face[k], w), FL_OK);
            }
            fl_render_options ro;
            fl_render_default_options(&ro);
            ro.quality = 3, ro.shadow_size = 256;
            CHECK_STATUS(fl_face_set_render(face[k], &ro), FL_OK);
            CHECK_STATUS(fl_face_update(face[k], frames[f].dt), FL_OK);
            const float light[3] = {frames[f].light ? 0.6f : -0.5f, 0.6f, 0.6f};
            fl_view view;
            fl_view_orbit(pkg, W, H, frames[f].camera ? 25.0f : 10.0f, 5.0f, 0.0f, light, &view);
            CHECK_STATUS(fl_gl_context_bind_target(ctx), FL_OK);
            fl_gl_clear(0.18f, 0.19f, 0.21f);
            CHECK_STATUS(fl_face_draw(face[k], &view), FL_OK);
            CHECK_STATUS(fl_gl_context_read_rgba(ctx, k ? ref : px), FL_OK);
        }
        for (int i = 0; i < W * H; i++) differ += memcmp(px + 4 * i, ref + 4 * i, 3) != 0, moved += memcmp(px + 4 * i, last + 4 * i, 3) != 0;
        memcpy(last, px, W * H * 4);
        printf("  rest kept, frame %zu: %d pixels differ from a face shaded every draw (%d from the last frame)\n", f, differ, moved);
        CHECK_MSG(differ == 0, "rest kept, frame %zu: %d pixels differ", f, differ);
        int changed = f > 0 && (frames[f].dt > 0 || (frames[f].weights && strcmp(frames[f].weights, held)) ||
                                frames[f].light != frames[f - 1].light || frames[f].camera != frames[f - 1].camera);
        if (frames[f].weights) held = frames[f].weights;
        CHECK_MSG(!changed || moved > 0, "rest kept, frame %zu: the picture did not change", f);
    }
    copied += fl_visible_set_keep(1);
    /* copied: frames 4, 7, 10, 13 (the third draw of the same inputs) */
    printf("  rest kept: %d draws copied the picture\n", copied);
    CHECK_MSG(copied == 4, "rest kept: %d draws copied the picture, not 4", copied);
    free(ref), free(last);
    for (int k = 0; k < 2; k++) fl_face_destroy(face[k]);
}

static void test_golden(void)
{
    char dir[1024];
    snprintf(dir, sizeof dir, "%s/demo.facepkg", fl_test_data());
    fl_package *pkg = NULL;
    if (fl_package_load(dir, &pkg) != FL_OK) {
        if (fl_test_ci()) CHECK_MSG(0, "%s: %s", dir, fl_last_error());
        else SKIP("%s: %s", dir, fl_last_error());
        return;
    }
    int update = getenv("FL_GOLDEN_UPDATE") && atoi(getenv("FL_GOLDEN_UPDATE"));
    fl_gl_context *ctx = NULL;
    CHECK_STATUS(fl_gl_context_create(FL_GL_OSMESA, W, H, &ctx), FL_OK);
    fl_face *face = NULL;
    fl_face_options gl = {0};
    gl.keep_pixels = 1;   /* for the CPU-path face after it */
    CHECK_STATUS(fl_face_create(pkg, &gl, &face), FL_OK);
    fl_face_set_parts(face, 0);   /* the skin passes alone: the parts have their own test (test_parts.c) */
    if (!ctx || !face) goto done;
    int n = fl_face_weight_count(face);
    float *w = calloc((size_t)n + 1, sizeof(float));
    enum { CASES = sizeof cases / sizeof cases[0] };
    uint8_t *px = malloc(W * H * 4), *kept[CASES] = {0};
    for (size_t c = 0; c < CASES; c++) {
        const golden_case *g = &cases[c];
        render_case(face, ctx, g, w, px);
        if ((kept[c] = malloc(W * H * 4))) memcpy(kept[c], px, W * H * 4);
        char path[1200];
        snprintf(path, sizeof path, GOLDEN_DIR "/%s.png", g->name);
        if (update) {
            CHECK_MSG(stbi_write_png(path, W, H, 4, px, W * 4), "cannot write %s", path);
            printf("  wrote %s\n", path);
            continue;
        }
        int gw = 0, gh = 0, gn = 0;
        uint8_t *ref = stbi_load(path, &gw, &gh, &gn, 4);
        CHECK_MSG(ref && gw == W && gh == H, "%s missing or not %dx%d: regenerate (see the top of this file)", path, W, H);
        if (ref && gw == W && gh == H) {
            double p = psnr(px, ref, W * H * 4);
            if (p >= 1e9) printf("  %-18s identical\n", g->name);
            else printf("  %-18s PSNR %.1f dB\n", g->name, p);
            CHECK_MSG(p >= GOLDEN_PSNR, "%s: PSNR %.1f dB < %.0f", g->name, p, GOLDEN_PSNR);
        }
        stbi_image_free(ref);
    }
    /* each level's pass changes the picture (level 1 adds the normal map and wrinkles, which
     * the default face has none of yet) */
    if (kept[0] && kept[2] && kept[3]) {
        double p20 = psnr(kept[2], kept[0], W * H * 4), p32 = psnr(kept[3], kept[2], W * H * 4);
        printf("  quality 2 vs 0 (shadows): %.1f dB; 3 vs 2 (scattering): %.1f dB\n", p20, p32);
        CHECK(p20 < 45.0 && p32 < 50.0);
    }
    if (!update) check_cpu_path(pkg, ctx, w, kept, px);
    if (!update) check_shadow_kept(pkg, ctx, w, px);
    if (!update) check_rest_kept(pkg, ctx, w, px);
    if (!update) check_cpu_raster(pkg, ctx, w, px);   /* (last: its face releases the package's pixels) */
    for (size_t k = 0; k < CASES; k++) free(kept[k]);
    free(w), free(px);
done:
    fl_face_destroy(face);
    fl_gl_context_destroy(ctx);
    fl_package_free(pkg);
}

int main(void)
{
    RUN(test_golden);
    return FL_TEST_REPORT();
}
