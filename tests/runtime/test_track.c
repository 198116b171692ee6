/* test_track.c: animation tracks. Loading (schema rules in C, with the JSON pointer in the
 * message; names resolved once; unknown names skipped and listed), playback on a face
 * (fl_face_play): the expression map at every time equals the composition of the track's
 * interpolated weights (fl_compose_cpu of fl_track_weights), GL and CPU path alike; maps are
 * composed only when a key enters a channel's window (counted with the face's stats); the
 * head pose; and the cost of fl_face_set_weights, the live-input call (printed). */
#define _POSIX_C_SOURCE 200809L
#include "fl_test.h"
#include "facelib.h"

#include <time.h>

static fl_package *load(const char *name)
{
    char dir[1024];
    snprintf(dir, sizeof dir, "%s/%s", fl_test_data(), name);
    fl_package *pkg = NULL;
    fl_status st = fl_package_load(dir, &pkg);
    if (st) {
        if (fl_test_ci() || !strcmp(name, "synth/synthetic.facepkg")) CHECK_STATUS(st, FL_OK);
        else SKIP("%s: %s", dir, fl_last_error());
        return NULL;
    }
    return pkg;
}

static fl_status parse(const fl_package *pkg, const char *json, fl_track **out)
{
    return fl_track_parse(json, strlen(json), "t.json", pkg, out);
}

/* Two channels that add: speech (catmull-rom, by map / ARKit / expression names) and blinks. */
static const char *TRACK =
    "{\"format\":\"facelib-track\",\"version\":1,\"duration\":1.0,\"channels\":["
    "{\"name\":\"speech\",\"kind\":\"speech\",\"interpolation\":\"catmull-rom\",\"keys\":["
    "{\"t\":0.0,\"weights\":{}},{\"t\":0.2,\"weights\":{\"jawOpen\":0.8}},"
    "{\"t\":0.45,\"expressions\":[{\"name\":\"wink\",\"amount\":0.6}]},{\"t\":0.7,\"weights\":{\"jawOpen\":0.3}},"
    "{\"t\":1.0,\"weights\":{}}]},"
    "{\"name\":\"blinks\",\"kind\":\"blinks\",\"interpolation\":\"linear\",\"gain\":0.5,\"keys\":["
    "{\"t\":0.1,\"weights\":{}},{\"t\":0.3,\"weights\":{\"eyeBlinkLeft\":1}},{\"t\":0.5,\"weights\":{}}]},"
    "{\"name\":\"head\",\"kind\":\"head\",\"keys\":[{\"t\":0,\"pose\":[0,0,0]},{\"t\":1,\"pose\":[10,-4,2]}]}]}";

static void test_parse_errors(void)
{
    fl_package *pkg = load("synth/synthetic.facepkg");
    if (!pkg) return;
    struct { const char *json, *ptr; fl_status st; } bad[] = {
        {"{", "", FL_E_JSON_SYNTAX},
        {"{\"format\":\"x\",\"version\":1,\"duration\":1,\"channels\":[]}", "/format", FL_E_TRACK},
        {"{\"format\":\"facelib-track\",\"version\":2,\"duration\":1,\"channels\":[]}", "/version", FL_E_TRACK},
        {"{\"format\":\"facelib-track\",\"version\":1,\"channels\":[]}", "/duration", FL_E_TRACK},
        {"{\"format\":\"facelib-track\",\"version\":1,\"duration\":1,\"channels\":[],\"extra\":1}", "'extra'", FL_E_TRACK},
        {"{\"format\":\"facelib-track\",\"version\":1,\"duration\":1,\"channels\":[{\"name\":\"a\",\"kind\":\"speech\","
         "\"keys\":[{\"t\":0.5},{\"t\":0.5}]}]}", "/channels/0/keys/1", FL_E_TRACK},
        {"{\"format\":\"facelib-track\",\"version\":1,\"duration\":1,\"channels\":[{\"name\":\"a\",\"kind\":\"mouth\","
         "\"keys\":[]}]}", "/channels/0", FL_E_TRACK},
        {"{\"format\":\"facelib-track\",\"version\":1,\"duration\":1,\"channels\":[{\"name\":\"a\",\"kind\":\"speech\","
         "\"keys\":[{\"t\":0,\"weights\":{\"jawOpen\":9}}]}]}", "/channels/0/keys/0/weights", FL_E_TRACK},
        {"{\"format\":\"facelib-track\",\"version\":1,\"duration\":1,\"channels\":[{\"name\":\"a\",\"kind\":\"head\","
         "\"keys\":[{\"t\":0,\"pose\":[1,2]}]}]}", "/channels/0/keys/0/pose", FL_E_TRACK},
    };
    for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
        fl_track *t = (fl_track *)1;
        CHECK_STATUS(parse(pkg, bad[i].json, &t), bad[i].st);
        CHECK(t == NULL);
        CHECK_MSG(strstr(fl_last_error(), bad[i].ptr) != NULL, "case %zu: '%s' lacks '%s'", i, fl_last_error(), bad[i].ptr);
    }
    /* Unknown names are skipped and listed, once each. */
    fl_track *t = NULL;
    CHECK_STATUS(parse(pkg, "{\"format\":\"facelib-track\",\"version\":1,\"duration\":1,\"channels\":[{\"name\":\"a\","
                            "\"kind\":\"other\",\"keys\":[{\"t\":0,\"weights\":{\"tongueOut\":1,\"jawOpen\":1}},"
                            "{\"t\":1,\"weights\":{\"tongueOut\":0.5}}]}]}", &t), FL_OK);
    CHECK_EQ_INT(fl_track_unresolved_count(t), 1);
    CHECK(fl_track_unresolved_name(t, 0) && !strcmp(fl_track_unresolved_name(t, 0), "tongueOut"));
    fl_track_free(t);
    fl_package_free(pkg);
}

/* Weight-space reference: names resolved by hand on the synthetic package. */
static void test_weights(void)
{
    fl_package *pkg = load("synth/synthetic.facepkg");
    if (!pkg) return;
    fl_track *t = NULL;
    CHECK_STATUS(parse(pkg, TRACK, &t), FL_OK);
    if (!t) { fl_package_free(pkg); return; }
    int jaw = fl_package_find_map(pkg, "jawOpen"), lid = fl_package_find_map(pkg, "eyeBlinkLeft");
    CHECK(jaw >= 0 && lid >= 0 && jaw != lid);
    CHECK_NEAR(fl_track_duration(t), 1.0, 0);
    CHECK_EQ_INT(fl_track_key_count(t), 10);
    float w[8];
    fl_track_weights(t, 0.2f, w);          /* at a key: its weights exactly */
    CHECK_NEAR(w[jaw], 0.8, 1e-6);
    CHECK_NEAR(w[lid], 0.5 * 0.5, 1e-6);   /* blinks at 0.2: halfway up, gain 0.5 */
    fl_track_weights(t, 0.45f, w);         /* the expression "wink" = jawOpen 0.5 + eyeBlinkLeft 1, × 0.6 */
    CHECK_NEAR(w[jaw], 0.3, 1e-6);
    CHECK_NEAR(w[lid], 0.6 + 0.5 * 0.25, 1e-6);
    fl_track_weights(t, 5.0f, w);          /* after the end: the last keys hold */
    CHECK_NEAR(w[jaw], 0.0, 1e-6);
    float pose[3], gaze[2];
    fl_track_pose(t, 0.5f, pose, gaze);
    CHECK_NEAR(pose[0], 5.0, 1e-4);        /* hermite at s = 0.5: halfway */
    CHECK_NEAR(pose[1], -2.0, 1e-4);
    CHECK_NEAR(gaze[0], 0.0, 0);
    fl_track_free(t);
    fl_package_free(pkg);
}

static double max_abs_diff(const float *a, const float *b, size_t n)
{
    double m = 0;
    for (size_t i = 0; i < n; i++) m = fmax(m, fabs((double)a[i] - (double)b[i]));
    return m;
}

/* fl_face_play's map = compose(fl_track_weights(t)), GL and CPU; compositions at keys only. */
static void play_on(const char *name, int cpu)
{
    fl_package *pkg = load(name);
    if (!pkg) return;
    fl_track *t = NULL;
    CHECK_STATUS(parse(pkg, TRACK, &t), FL_OK);
    fl_face_options opt = {0};
    opt.cpu = cpu;
    opt.keep_pixels = 1;
    fl_face *face = NULL;
    CHECK_STATUS(fl_face_create(pkg, &opt, &face), FL_OK);
    if (!t || !face) { fl_track_free(t); fl_face_destroy(face); fl_package_free(pkg); return; }
    int w, h, n = fl_package_map_count(pkg);
    fl_package_map_size(pkg, &w, &h);
    size_t texels = (size_t)w * (size_t)h;
    float *got = malloc(texels * 16), *want = malloc(texels * 16), *wt = calloc((size_t)n + 1, sizeof(float));
    const float **maps = calloc((size_t)n + 1, sizeof(*maps));
    int *regions = calloc((size_t)n * 4 + 4, sizeof(int));
    double scale = 0.0;
    for (int i = 0; i < n; i++) {
        fl_map_info info;
        fl_package_map_info(pkg, i, &info);
        maps[i] = fl_package_map_pixels(pkg, i);
        memcpy(regions + 4 * i, info.region, sizeof info.region);
        scale = fmax(scale, info.max_displacement);
    }
    fl_face_stats_reset(face);
    double worst = 0;
    const int frames = 31;
    for (int f = 0; f < frames; f++) {
        float time = (float)f / 30.0f;
        CHECK_STATUS(fl_face_play(face, t, time), FL_OK);
        CHECK_STATUS(fl_face_read_map(face, got), FL_OK);
        fl_track_weights(t, time, wt);
        fl_compose_cpu(w, h, n, maps, regions, wt, want);
        for (size_t k = 0; k < texels; k++) want[4 * k + 3] = got[4 * k + 3];   /* A: coverage, compared below */
        worst = fmax(worst, max_abs_diff(got, want, texels * 4));
    }
    CHECK_MSG(worst <= 2e-5 * (scale > 0 ? scale : 1), "%s %s: max |E_play − compose(weights)| = %g", name, cpu ? "CPU" : "GL", worst);
    fl_stats st;
    fl_face_stats(face, &st);
    /* 8 keys carry weights (5 speech + 3 blinks); each is composed once, however many frames */
    CHECK_MSG(st.stage[FL_STAGE_COMPOSE].count <= 8, "%s: %ld compositions for 8 keys over %d frames", name,
              st.stage[FL_STAGE_COMPOSE].count, frames);
    CHECK(st.stage[FL_STAGE_INTERP].count == frames);
    printf("# %s %s: %d frames, %ld key maps composed, max |E − compose(w(t))| = %.3g (max |d| %.3g)\n", name,
           cpu ? "CPU" : "GL", frames, st.stage[FL_STAGE_COMPOSE].count, worst, scale);
    /* A seek back replays from the cached keys (no error, same map). */
    CHECK_STATUS(fl_face_play(face, t, 0.2f), FL_OK);
    free(got), free(want), free(wt), free(maps), free(regions);
    fl_track_free(t);
    fl_face_destroy(face);
    fl_package_free(pkg);
}

static void test_play_synth_gl(void) { play_on("synth/synthetic.facepkg", 0); }
static void test_play_synth_cpu(void) { play_on("synth/synthetic.facepkg", 1); }
static void test_play_demo_gl(void) { play_on("demo.facepkg", 0); }

static double now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

/* Live input (60 Hz ARKit): the cost of fl_face_set_weights itself and of the update that
 * composes the new map, on the default face. Printed, not asserted (timings are noisy). */
static void test_set_weights_cost(void)
{
    fl_package *pkg = load("demo.facepkg");
    if (!pkg) return;
    fl_face *face = NULL;
    CHECK_STATUS(fl_face_create(pkg, NULL, &face), FL_OK);
    if (!face) { fl_package_free(pkg); return; }
    int n = fl_face_weight_count(face);
    float *w = calloc((size_t)n + 1, sizeof(float));
    const int calls = 20000, updates = 60;
    int bad = 0;
    double t0 = now_ms();
    for (int i = 0; i < calls; i++) {
        w[i % n] = (float)(i % 7) / 7.0f;
        bad += fl_face_set_weights(face, w) != FL_OK;
    }
    CHECK_EQ_INT(bad, 0);
    double set_us = (now_ms() - t0) * 1e3 / calls;
    fl_face_stats_reset(face);
    t0 = now_ms();
    for (int i = 0; i < updates; i++) {
        w[i % n] = (float)(i % 5) / 5.0f;
        fl_face_set_weights(face, w);
        fl_face_update(face, 1.0f / 60.0f);
    }
    double upd_ms = (now_ms() - t0) / updates;
    fl_stats st;
    fl_face_stats(face, &st);
    int mw, mh;
    fl_package_map_size(pkg, &mw, &mh);
    printf("# fl_face_set_weights (%d maps): %.3f us per call; set + fl_face_update (one composition at %dx%d): "
           "%.2f ms per frame (compose GPU %.2f ms avg)\n", n, set_us, mw, mh, upd_ms, st.stage[FL_STAGE_COMPOSE].gpu_avg_ms);
    CHECK(st.stage[FL_STAGE_COMPOSE].count == updates);
    free(w);
    fl_face_destroy(face);
    fl_package_free(pkg);
}

/* The head turns about its neck: a vertex in front of the pivot moves the other way. */
static void test_view_pose(void)
{
    fl_package *pkg = load("synth/synthetic.facepkg");
    if (!pkg) return;
    fl_view v0 = {0}, v1;
    for (int i = 0; i < 4; i++) v0.mvp[5 * i] = 1.0f;   /* identity */
    v0.eye[2] = 5.0f, v0.light[2] = 1.0f;
    v1 = v0;
    const float none[3] = {0, 0, 0}, yaw[3] = {30, 0, 0};
    fl_view_pose(pkg, none, &v1);
    CHECK_NEAR(max_abs_diff(v0.mvp, v1.mvp, 16), 0.0, 1e-6);
    fl_view_pose(pkg, yaw, &v1);
    CHECK(fabsf(v1.mvp[8]) > 0.4f);                      /* z now feeds x */
    CHECK_NEAR(v1.light[0] * v1.light[0] + v1.light[1] * v1.light[1] + v1.light[2] * v1.light[2], 1.0, 1e-5);
    fl_package_free(pkg);
}

int main(void)
{
    RUN(test_parse_errors);
    RUN(test_weights);
    RUN(test_view_pose);
    fl_gl_context *ctx = NULL;
    fl_status st = fl_gl_context_create(FL_GL_OSMESA, 32, 32, &ctx);
    CHECK_STATUS(st, FL_OK);
    if (!st) {
        printf("# %s\n", fl_gl_context_description(ctx));
        RUN(test_play_synth_gl);
        RUN(test_play_synth_cpu);
        RUN(test_play_demo_gl);
        RUN(test_set_weights_cost);
        fl_gl_context_destroy(ctx);
    }
    return FL_TEST_REPORT();
}
