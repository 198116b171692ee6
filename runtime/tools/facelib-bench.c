/* facelib-bench: per-stage timing (average/min/max) and memory of a package on OSMesa, for
 * the GL passes and for the CPU references, and the ratio GL / CPU per stage.
 *
 *   facelib-bench PACKAGE [--frames N] [--size WxH] [--backend osmesa|egl] [--half]
 *
 * Each run animates N frames of changing weights (compose + skin simulation + draw), then N
 * frames between key expressions (interpolation + simulation + draw), once with every stage
 * in GL and once on the CPU reference path (drawing through GL). Then the rendering passes
 * (shadow, irradiance, blur, composition) at each quality level 0–3, stages as rows and
 * levels as columns (the paper's table 1), with the GPU memory each level's targets hold
 * (--render-frames N frames each, 0 = skip). Absolute times only mean something on a GPU;
 * on llvmpipe compare ratios measured in one run.
 *
 *   --json FILE [--cpu-only] [--threads N] [--lod L] [--quality Q] [--readback] [--quantised]: scenarios timed
 *   apart and the per-vertex peer, as JSON (bench_scenarios.h; issue 7's scripts/bench_levels.py); --readback
 *   reads each frame's pixels back inside the frames' time, one frame late (pixel buffers; --readback-sync:
 *   each at its frame's end); --quantised: the CPU path's maps quantised
 *   (fl_face_options.compose_quantised). */
#define _POSIX_C_SOURCE 200809L
#include "facelib.h"
#include "bench_scenarios.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Frames of changing weights (compose every frame) and a draw each; frame −1 warms up
 * (shader compiles, first uploads, targets made) and the stats restart after it. */
static fl_status changing_weights(fl_face *face, fl_gl_context *ctx, const fl_view *view, float *wt, int frames)
{
    int n = fl_face_weight_count(face);
    fl_status st = FL_OK;
    for (int f = -1; f < frames && !st; f++) {
        if (f == 0) fl_face_stats_reset(face);
        for (int i = 0; i < n; i++) wt[i] = 0.5f + 0.5f * (float)((i * 7 + f * 3 + 33) % 11) / 10.0f * (i % 3 == 0);
        st = fl_face_set_weights(face, wt);
        if (!st) st = fl_face_update(face, 1.0f / 60);
        if (!st) st = fl_gl_context_bind_target(ctx);
        fl_gl_clear(0, 0, 0);
        if (!st) st = fl_face_draw(face, view);
    }
    return st;
}

static int run(fl_package *pkg, fl_gl_context *ctx, int cpu, int half, int frames, int w, int h, fl_stats *out)
{
    fl_face_options opt = {0};
    opt.cpu = cpu, opt.half = half, opt.simulate = 1, opt.keep_pixels = 1;
    fl_face *face = NULL;
    fl_status st = fl_face_create(pkg, &opt, &face);
    if (st) { fprintf(stderr, "facelib-bench: %s\n", fl_last_error()); return 1; }
    int n = fl_face_weight_count(face);
    float *wt = calloc((size_t)n + 1, sizeof(float));
    fl_view view;
    fl_face_view_default(face, w, h, 0.0f, &view);
    st = changing_weights(face, ctx, &view, wt, frames);
    for (int k = 0; k < 4 && !st; k++) {   /* key expressions a quarter second apart */
        for (int i = 0; i < n; i++) wt[i] = (float)((i + k) % 4 == 0);
        st = fl_face_key(face, 0.25f * (float)k + 1000.0f, wt);
    }
    fl_face_update(face, 1000.0f - 1.0f / 60 * (float)frames);   /* jump to the first key */
    for (int f = 0; f < frames && !st; f++) {
        st = fl_face_update(face, 0.75f / (float)frames);
        if (!st) st = fl_gl_context_bind_target(ctx);
        fl_gl_clear(0, 0, 0);
        if (!st) st = fl_face_draw(face, &view);
    }
    if (st) fprintf(stderr, "facelib-bench: %s\n", fl_last_error());
    fl_face_stats(face, out);
    free(wt);
    fl_face_destroy(face);
    return st ? 1 : 0;
}

/* Rendering passes per quality level: one face, the level switched between runs. */
static int render_levels(fl_package *pkg, fl_gl_context *ctx, int frames, int w, int h)
{
    static const fl_stage rows[] = {FL_STAGE_WRINKLES, FL_STAGE_SHADOW, FL_STAGE_IRRADIANCE, FL_STAGE_BLUR, FL_STAGE_DRAW};
    enum { ROWS = sizeof rows / sizeof rows[0] };
    double ms[ROWS][4] = {{0}}, total[4] = {0}, mb[4] = {0};
    int seen[ROWS] = {0};
    fl_face_options opt = {0};
    opt.keep_pixels = 1;
    fl_face *face = NULL;
    fl_status st = fl_face_create(pkg, &opt, &face);
    int n = face ? fl_face_weight_count(face) : 0;
    float *wt = calloc((size_t)n + 1, sizeof(float));
    fl_view view;
    if (!st) fl_face_view_default(face, w, h, 0.0f, &view);
    fl_stats base;
    fl_face_stats(face, &base);
    for (int q = 0; q < 4 && !st; q++) {
        fl_render_options ro;
        fl_render_default_options(&ro);
        ro.quality = q;
        st = fl_face_set_render(face, &ro);
        if (!st) st = changing_weights(face, ctx, &view, wt, frames);
        fl_stats s;
        fl_face_stats(face, &s);
        for (int r = 0; r < ROWS; r++) {
            const fl_stage_stats *a = &s.stage[rows[r]];
            double t = a->gpu_avg_ms > 0 ? a->gpu_avg_ms : a->cpu_avg_ms;
            ms[r][q] = a->count ? t : -1.0;
            if (a->count) seen[r] = 1, total[q] += t;
        }
        mb[q] = (double)(s.gpu_bytes - base.gpu_bytes) / 1048576.0;   /* targets made so far (kept between levels) */
    }
    if (st) fprintf(stderr, "facelib-bench: %s\n", fl_last_error());
    else {
        printf("\nrendering passes, ms per frame (GL timer, else wall), %d frames per level, %dx%d viewport:\n", frames, w, h);
        printf("%-12s %10s %10s %10s %10s\n", "stage", "quality 0", "quality 1", "quality 2", "quality 3");
        for (int r = 0; r < ROWS; r++) {
            if (!seen[r]) continue;
            printf("%-12s", rows[r] == FL_STAGE_DRAW ? "composition" : base.stage[rows[r]].name);
            for (int q = 0; q < 4; q++) ms[r][q] < 0 ? printf(" %10s", "-") : printf(" %10.2f", ms[r][q]);
            printf("\n");
        }
        printf("%-12s %10.2f %10.2f %10.2f %10.2f\n", "total", total[0], total[1], total[2], total[3]);
        printf("%-12s %10.2f %10.2f %10.2f %10.2f   (GPU MB the passes' targets add, cumulative)\n", "pass memory",
               mb[0], mb[1], mb[2], mb[3]);
    }
    free(wt);
    fl_face_destroy(face);
    return st ? 1 : 0;
}

int main(int argc, char **argv)
{
    const char *pkg_dir = NULL, *json = NULL;
    int frames = 20, w = 256, h = 256, half = 0, backend = FL_GL_OSMESA, render_frames = 3, cpu_only = 0, threads = 0, lod = 0, quality = -1,
        readback = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--frames") && i + 1 < argc) frames = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--size") && i + 1 < argc) { if (sscanf(argv[++i], "%dx%d", &w, &h) != 2) w = h = 0; }
        else if (!strcmp(argv[i], "--backend") && i + 1 < argc) backend = !strcmp(argv[++i], "egl") ? FL_GL_EGL : FL_GL_OSMESA;
        else if (!strcmp(argv[i], "--half")) half = 1;
        else if (!strcmp(argv[i], "--render-frames") && i + 1 < argc) render_frames = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--json") && i + 1 < argc) json = argv[++i];
        else if (!strcmp(argv[i], "--cpu-only")) cpu_only = 1;
        else if (!strcmp(argv[i], "--threads") && i + 1 < argc) threads = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--lod") && i + 1 < argc) lod = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--quality") && i + 1 < argc) quality = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--readback")) readback = 1;
        else if (!strcmp(argv[i], "--readback-sync")) readback = 1, bench_sync_read = 1;
        else if (!strcmp(argv[i], "--quantised")) bench_quantised = 1;
        else if (argv[i][0] != '-' && !pkg_dir) pkg_dir = argv[i];
        else { pkg_dir = NULL; break; }
    }
    if (!pkg_dir || frames < 1 || render_frames < 0 || threads < 0 || w < 1 || h < 1 || w > 8192 || h > 8192) {
        fprintf(stderr, "usage: facelib-bench PACKAGE [--frames N] [--size WxH] [--backend osmesa|egl] [--half] [--render-frames N]\n"
                        "                     [--json FILE [--cpu-only] [--threads N] [--lod L (-1 = coarsest)] [--quality 0-3] [--readback | --readback-sync] [--quantised]]\n");
        return 2;
    }
    fl_package *pkg = NULL;
    fl_status st = fl_package_load(pkg_dir, &pkg);
    if (st) { fprintf(stderr, "facelib-bench: %s\n", fl_last_error()); return 2; }
    fl_gl_context *ctx = NULL;
    if ((st = fl_gl_context_create(backend, w, h, &ctx))) {
        fprintf(stderr, "facelib-bench: %s\n", fl_last_error());
        fl_package_free(pkg);
        return 1;
    }
    if (json) {
        if (readback && !(bench_pixels = malloc((size_t)w * (size_t)h * 4))) { fprintf(stderr, "facelib-bench: out of memory\n"); return 1; }
        int rc = run_json(pkg, ctx, json, frames, w, h, half, threads, lod, cpu_only, quality);
        free(bench_pixels);
        fl_gl_context_destroy(ctx);
        fl_package_free(pkg);
        return rc;
    }
    fl_stats g, c;
    int rc = run(pkg, ctx, 0, half, frames, w, h, &g) || run(pkg, ctx, 1, half, frames, w, h, &c);
    if (!rc) {
        int mw, mh;
        fl_package_map_size(pkg, &mw, &mh);
        fl_mesh_view m;
        fl_package_lod(pkg, 0, &m);
        printf("package %s: %u vertices, %u triangles, %d maps of %dx%d (%s), %s target, %dx%d viewport, %d+%d frames\n",
               fl_package_name(pkg), m.vertex_count, m.index_count / 3, fl_package_map_count(pkg), mw, mh,
               fl_package_map_is_half(pkg) ? "half" : "float", half ? "RGBA16F" : "RGBA32F", w, h, frames, frames);
        printf("context %s\n", fl_gl_context_description(ctx));
        printf("%-9s %6s | %-26s | %-22s | %-26s | %s\n", "stage", "runs", "GL wall ms avg/min/max", "GL timer ms avg/min/max",
               "CPU ref ms avg/min/max", "GL/CPU");
        for (int s = 0; s < FL_STAGE_COUNT; s++) {
            const fl_stage_stats *a = &g.stage[s], *b = &c.stage[s];
            if (!a->count && !b->count) continue;
            char ratio[32] = "-";
            if (a->count && b->count && b->cpu_avg_ms > 0) snprintf(ratio, sizeof ratio, "%.2f", a->cpu_avg_ms / b->cpu_avg_ms);
            printf("%-9s %6ld | %8.3f %8.3f %8.3f | %6.3f %6.3f %8.3f | %8.3f %8.3f %8.3f | %s\n", a->name,
                   a->count ? a->count : b->count, a->cpu_avg_ms, a->cpu_min_ms, a->cpu_max_ms, a->gpu_avg_ms,
                   a->gpu_min_ms, a->gpu_max_ms, b->cpu_avg_ms, b->cpu_min_ms, b->cpu_max_ms, ratio);
        }
        printf("(draw on the CPU path = drawing the uploaded displaced vertices; displace on GL happens inside draw)\n");
        /* The bench keeps the package's pixels for its CPU-reference run; an application's GL
         * face frees them after upload, so they are shown apart. */
        double kept = fl_package_cpu_bytes(pkg) / 1048576.0;
        printf("memory, GL face:  GPU %.2f MB in %d textures + %d buffers, CPU %.2f MB of its own "
               "(+ %.2f MB package pixels kept for the CPU run)\n", g.gpu_bytes / 1048576.0,
               g.textures, g.buffers, g.cpu_bytes / 1048576.0 - kept, kept);
        printf("memory, CPU path: GPU %.2f MB in %d textures + %d buffers, CPU %.2f MB\n", c.gpu_bytes / 1048576.0,
               c.textures, c.buffers, c.cpu_bytes / 1048576.0);
        if (render_frames > 0) rc = render_levels(pkg, ctx, render_frames, w, h);
    }
    fl_gl_context_destroy(ctx);
    fl_package_free(pkg);
    return rc;
}
