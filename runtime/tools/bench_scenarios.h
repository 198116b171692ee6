/* bench_scenarios.h: facelib-bench --json (issue 7; scripts/bench_levels.py runs it per level).
 * Three scenarios timed apart on the CPU path (and the GL path unless --cpu-only):
 *   live: a 60 Hz ARKit-style stream, every weight changes every frame (compose each frame);
 *   held: key expressions a quarter second apart (interpolation each frame: the paper's case);
 *   rest: one expression held after it settled (the skin asleep);
 * each with its frame time (wall and process CPU), frames per second and per-stage ms, and
 * beside them the per-vertex peer on the same vertices: a plain C blend loop over the maps'
 * own per-vertex shapes (each map displaced alone), whose shapes it writes as
 * FILE.shapes.f32 for the numpy/BLAS peer. Included by facelib-bench.c only. */
#ifndef FL_BENCH_SCENARIOS_H
#define FL_BENCH_SCENARIOS_H

#include "facelib.h"
#include "fl_displace_simd.h"   /* private: the kernel comparison names the CPU path's displacement kernel */
#include "fl_threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static double proc_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static double peak_rss_mb(void)
{
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    double kb = 0;
    while (f && fgets(line, sizeof line, f))
        if (!strncmp(line, "VmHWM:", 6)) kb = atof(line + 6);
    if (f) fclose(f);
    return kb / 1024.0;
}

/* the live stream's weights at frame f: every weight moves every frame */
static void live_weights(int n, int f, float *wt)
{
    for (int i = 0; i < n; i++) wt[i] = 0.5f + 0.45f * sinf(0.21f * (float)f + 1.7f * (float)i);
}

/* ---- --json: scenarios apart, and the per-vertex peer ------------------------------------ */
typedef struct scenario_result { fl_stats st; double frame_ms, frame_min_ms, frame_proc_ms; int frames; } scenario_result;

/* --readback: each frame's pixels come back (row 0 top), the whole headless frame: one frame late
 * through a pixel buffer (fl_gl_context_read_rgba_late: frame f's CPU stages run while the GL
 * finishes frame f − 1), the last frame of a scenario waited for inside its time; --readback-sync:
 * each frame read and waited for at its end (glReadPixels). Without either a frame ends when its
 * draw calls are issued (the GL may still be working: GL timer results are read late). */
static uint8_t *bench_pixels;
static int bench_sync_read;   /* --readback-sync */
static int bench_quantised;   /* --quantised: fl_face_options.compose_quantised on the CPU path */

static fl_status frame(fl_face *face, fl_gl_context *ctx, const fl_view *view, float dt, int last)
{
    fl_status st = fl_face_update(face, dt);
    if (!st) st = fl_gl_context_bind_target(ctx);
    fl_gl_clear(0, 0, 0);
    if (!st) st = fl_face_draw(face, view);
    int got = 0;
    if (!st && bench_pixels && !bench_sync_read) st = fl_gl_context_read_rgba_late(ctx, bench_pixels, &got);
    if (!st && bench_pixels && (bench_sync_read || last)) st = fl_gl_context_read_rgba(ctx, bench_pixels);
    return st;
}

/* scenario 0 live, 1 held keys, 2 rest */
static fl_status scenario(fl_face *face, fl_gl_context *ctx, const fl_view *view, int which, int frames,
                          scenario_result *r)
{
    int n = fl_face_weight_count(face);
    float *wt = calloc((size_t)n + 1, sizeof(float));
    fl_status st = FL_OK;
    memset(r, 0, sizeof *r);
    if (which == 1) {   /* keys a quarter second apart, one key ahead of the frames */
        int keys = (int)ceilf((float)(frames + 2) / 60.0f / 0.25f) + 3;
        if (keys > 60) keys = 60;
        for (int k = 0; k < keys && !st; k++) {
            for (int i = 0; i < n; i++) wt[i] = (float)((i + k) % 4 == 0) * (0.6f + 0.4f * (float)(k % 2));
            st = fl_face_key(face, 0.25f * (float)k + 1000.0f, wt);
        }
        if (!st) st = fl_face_update(face, 1000.0f);   /* (advances the face's clock to the first key) */
    } else if (which == 2) {   /* settle on one expression (2 s, untimed) */
        live_weights(n, 7, wt);
        st = fl_face_set_weights(face, wt);
        for (int f = 0; f < 60 && !st; f++) st = fl_face_update(face, 1.0f / 60);   /* 1 s, not drawn */
    }
    for (int f = -2; f < frames && !st; f++) {
        if (f == 0) fl_face_stats_reset(face);   /* two warm-up frames */
        if (which == 0) {
            live_weights(n, f, wt);
            st = fl_face_set_weights(face, wt);
        }
        double t0 = now_ms(), p0 = proc_ms();
        if (!st) st = frame(face, ctx, view, 1.0f / 60, f == frames - 1);
        double ms = now_ms() - t0;
        if (f >= 0) {
            r->frame_ms += ms / frames;
            r->frame_proc_ms += (proc_ms() - p0) / frames;
            if (f == 0 || ms < r->frame_min_ms) r->frame_min_ms = ms;
        }
    }
    r->frames = frames;
    fl_face_stats(face, &r->st);
    free(wt);
    return st;
}

/* per-vertex shapes of the maps on this LOD: each map displaced alone at weight 1 */
static fl_status vertex_shapes(fl_package *pkg, fl_gl_context *ctx, int lod, float **out, float **rest, uint32_t *nv)
{
    fl_face_options opt = {0};
    opt.cpu = 1, opt.keep_pixels = 1;
    fl_face *face = NULL;
    fl_status st = fl_face_create(pkg, &opt, &face);
    if (st) return st;
    fl_face_set_lod(face, lod);
    fl_mesh_view m;
    fl_package_lod(pkg, lod, &m);
    int n = fl_face_weight_count(face);
    size_t V3 = (size_t)m.vertex_count * 3;
    float *sh = malloc(sizeof(float) * V3 * (size_t)(n > 0 ? n : 1)), *nrm = malloc(sizeof(float) * V3);
    float *wt = calloc((size_t)n + 1, sizeof(float));
    *rest = malloc(sizeof(float) * V3);
    for (int i = 0; i < n && !st; i++) {
        memset(wt, 0, sizeof(float) * (size_t)n);
        wt[i] = 1.0f;
        st = fl_face_set_weights(face, wt);
        if (!st) st = fl_face_displaced(face, sh + V3 * (size_t)i, nrm);
        for (size_t k = 0; k < V3 && !st; k++) sh[V3 * (size_t)i + k] -= m.positions[k];
    }
    memcpy(*rest, m.positions, sizeof(float) * V3);
    (void)ctx;
    free(nrm), free(wt);
    fl_face_destroy(face);
    *out = sh, *nv = m.vertex_count;
    return st;
}

/* the plain C blend loop a user would write: p = rest + Σ w_i·shape_i (zero weights skipped) */
static double peer_c(const float *shapes, const float *rest, int n, uint32_t nv, int frames, float *out, double *proc)
{
    size_t V3 = (size_t)nv * 3;
    float *wt = calloc((size_t)n + 1, sizeof(float));
    double best = 1e30, sum = 0, psum = 0;
    for (int f = -2; f < frames; f++) {
        live_weights(n, f, wt);
        double t0 = now_ms(), p0 = proc_ms();
        memcpy(out, rest, sizeof(float) * V3);
        for (int i = 0; i < n; i++) {
            float a = wt[i];
            if (a == 0.0f) continue;
            const float *s = shapes + V3 * (size_t)i;
            for (size_t k = 0; k < V3; k++) out[k] += a * s[k];
        }
        double ms = now_ms() - t0, pms = proc_ms() - p0;
        if (f >= 0) sum += ms, psum += pms, best = ms < best ? ms : best;
    }
    free(wt);
    (void)best;
    *proc = psum / frames;
    return sum / frames;
}

static void json_stats(FILE *o, const scenario_result *r)
{
    fprintf(o, "{\"frames\": %d, \"frame_ms\": %.4f, \"frame_min_ms\": %.4f, \"frame_proc_ms\": %.4f, \"fps\": %.2f, "
            "\"fps_min_frame\": %.2f, \"stages\": {", r->frames, r->frame_ms, r->frame_min_ms, r->frame_proc_ms,
            r->frame_ms > 0 ? 1000.0 / r->frame_ms : 0.0, r->frame_min_ms > 0 ? 1000.0 / r->frame_min_ms : 0.0);
    int first = 1;
    for (int s = 0; s < FL_STAGE_COUNT; s++) {
        const fl_stage_stats *a = &r->st.stage[s];
        if (!a->name) continue;
        /* ms per frame: a stage that ran k times in N frames costs k/N of its average */
        double per_frame = r->frames ? a->cpu_avg_ms * (double)a->count / (double)r->frames : 0.0;
        double proc_frame = r->frames ? a->proc_avg_ms * (double)a->count / (double)r->frames : 0.0;
        fprintf(o, "%s\"%s\": {\"runs\": %ld, \"ms_per_frame\": %.4f, \"proc_ms_per_frame\": %.4f, \"avg_ms\": %.4f, "
                "\"min_ms\": %.4f, \"max_ms\": %.4f, \"gpu_avg_ms\": %.4f}", first ? "" : ", ", a->name, a->count,
                per_frame, proc_frame, a->cpu_avg_ms, a->cpu_min_ms, a->cpu_max_ms, a->gpu_avg_ms);
        first = 0;
    }
    fprintf(o, "}, \"cpu_mb\": %.3f, \"gpu_mb\": %.3f}", r->st.cpu_bytes / 1048576.0, r->st.gpu_bytes / 1048576.0);
}

/* The stage kernels against their dense references, one thread, this thread's CPU time:
 * fl_compose_cpu vs fl_compose_sparse (live weights), fl_sim_step_cpu vs fl_sim_grid_step
 * (every tile awake), per call. */
static double thread_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static double wall_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

/* The sparse compose's floor on one core: the time to read its bytes once, in order (2 KB
 * prefetched ahead, as the kernel does) and do nothing with them, after 64 MB of other reads
 * (as the frame's other stages leave the cache), thread CPU, median. Composition cannot beat it
 * without storing fewer bytes (docs/DESIGN.md §4.1). */
static volatile uint64_t read_sink;

static double read_floor_ms(size_t bytes, int reps)
{
    size_t n = bytes / 8 + 8, nj = (size_t)8 << 20;
    uint64_t *buf = malloc(n * 8), *junk = malloc(nj * 8), sum = 0;
    double *t = calloc((size_t)reps, sizeof *t), med = 0;
    if (buf && junk && t) {
        for (size_t i = 0; i < n; i++) buf[i] = i * 0x9e3779b97f4a7c15ull;
        for (size_t i = 0; i < nj; i++) junk[i] = i;
        for (int r = 0; r < reps; r++) {
            for (size_t i = 0; i < nj; i += 8) sum += junk[i];   /* one read per line: no write-backs */
            uint64_t a0 = 0, a1 = 0, a2 = 0, a3 = 0;
            double t0 = thread_ms();
            for (size_t i = 0; i + 8 <= n; i += 8) {
                __builtin_prefetch(buf + i + 256);
                a0 += buf[i] + buf[i + 4], a1 += buf[i + 1] + buf[i + 5], a2 += buf[i + 2] + buf[i + 6], a3 += buf[i + 3] + buf[i + 7];
            }
            t[r] = thread_ms() - t0;
            sum += a0 ^ a1 ^ a2 ^ a3;
        }
        qsort(t, (size_t)reps, sizeof *t, cmp_double);
        med = t[reps / 2];
        read_sink = sum;   /* so the loads stay */
    }
    free(buf), free(junk), free(t);
    return med;
}

/* fl_displace_cpu (plain C) vs the CPU path's kernel (AVX2 where there) on one thread, per call */
static void displace_kernels(FILE *o, fl_package *pkg, int lod, const float *map, int w, int h, int reps)
{
    fl_mesh_view m;
    fl_displace_rings r;
    if (fl_package_lod(pkg, lod, &m) || fl_displace_rings_build(&m, &r)) return;
    size_t n3 = (size_t)m.vertex_count * 3;
    float *p = malloc(n3 * 4), *n = malloc(n3 * 4), *sums = malloc(((size_t)r.group_count + 1) * 16);
    double t[2] = {0};
    for (int k = 0; k < reps; k++) {
        double t0 = thread_ms();
        fl_displace_cpu(&m, &r, w, h, map, p, n);
        double t1 = thread_ms();
        fl_displace_cpu_threads(&m, &r, w, h, map, p, n, sums, NULL);
        double t2 = thread_ms();
        t[0] += (t1 - t0) / reps, t[1] += (t2 - t1) / reps;
    }
    fprintf(o, ", \"displace_c_ms\": %.4f, \"displace_fast_ms\": %.4f, \"displace_kernel\": \"%s\"", t[0], t[1],
            fl_displace_avx2_usable() ? "avx2" : "c");
    fprintf(stderr, "kernels: displace (lod %d, %u vertices) plain C %.3f ms, %s %.3f ms\n", lod, m.vertex_count, t[0],
            fl_displace_avx2_usable() ? "AVX2" : "C", t[1]);
    free(p), free(n), free(sums);
    fl_displace_rings_free(&r);
}

static void kernels(FILE *o, fl_package *pkg, int lod, int reps, int threads)
{
    int w, h, n = fl_package_map_count(pkg);
    fl_package_map_size(pkg, &w, &h);
    size_t texels = (size_t)w * (size_t)h;
    const float **maps = calloc((size_t)n + 1, sizeof *maps);
    int *reg = calloc((size_t)n * 4 + 4, sizeof(int));
    float *cov = calloc(texels, sizeof(float)), *chart = calloc(texels, sizeof(float)), *wt = calloc((size_t)n + 1, sizeof(float));
    float *E = calloc(texels * 4, sizeof(float)), *D[3];
    for (int k = 0; k < 3; k++) D[k] = calloc(texels * 4, sizeof(float));
    for (int i = 0; i < n; i++) {
        fl_map_info info;
        fl_package_map_info(pkg, i, &info);
        memcpy(reg + 4 * i, info.region, sizeof info.region);
        maps[i] = fl_package_map_pixels(pkg, i);
        for (size_t t = 0; maps[i] && t < texels; t++) if (maps[i][4 * t + 3] > 0.0f) cov[t] = 1.0f;
    }
    fl_sim_chart_ids(w, h, cov, chart);
    fl_sparse_maps *s = NULL;
    fl_sim_grid *g = NULL;
    fl_sim_params p;
    fl_sim_default_params(&p);
    float hdt = 1.0f / 60 / (float)fl_sim_substeps(&p, 1.0f / 60);
    double t[4] = {0};
    if (!fl_sparse_maps_build(w, h, n, maps, reg, &s) && !fl_sim_grid_create(w, h, chart, &g)) {
        for (int r = 0; r < reps; r++) {
            live_weights(n, r, wt);
            double t0 = thread_ms();
            fl_compose_cpu(w, h, n, maps, reg, wt, E);
            double t1 = thread_ms();
            fl_compose_sparse(s, wt, NULL, E);
            double t2 = thread_ms();
            fl_sim_step_cpu(w, h, &p, hdt, chart, E, D[r % 3], D[(r + 2) % 3], D[(r + 1) % 3]);
            double t3 = thread_ms();
            fl_sim_grid_wake(g, NULL, NULL);
            fl_sim_grid_step(g, &p, hdt, 0.0f, E, D[r % 3], D[(r + 2) % 3], D[(r + 1) % 3], NULL);
            double t4 = thread_ms();
            t[0] += (t1 - t0) / reps, t[1] += (t2 - t1) / reps, t[2] += (t3 - t2) / reps, t[3] += (t4 - t3) / reps;
        }
        /* the same compose on the bench's thread pool, wall time (both cores by default: the
         * issue's thread option), median and best of 4·reps calls */
        fl_threads *pool = NULL;
        fl_threads_create(threads, &pool);
        int tw_n = 4 * reps, nthreads = fl_threads_count(pool);
        double *tw = calloc((size_t)tw_n, sizeof *tw);
        for (int r = 0; tw && r < tw_n; r++) {
            live_weights(n, r, wt);
            double t0 = wall_ms();
            fl_compose_sparse(s, wt, pool, E);
            tw[r] = wall_ms() - t0;
        }
        if (tw) qsort(tw, (size_t)tw_n, sizeof *tw, cmp_double);
        fl_threads_destroy(pool);
        double floor_ms = read_floor_ms(fl_sparse_maps_bytes(s), 4 * reps);
        size_t mt = 0, ot = 0;
        fl_sparse_maps_counts(s, &mt, &ot);
        fprintf(o, ", \"kernels\": {\"compose_dense_ms\": %.4f, \"compose_sparse_ms\": %.4f, \"sim_substep_dense_ms\": %.4f, "
                "\"sim_substep_tiles_ms\": %.4f, \"substeps_60hz\": %d, \"map_tiles\": %zu, \"map_tiles_dense\": %zu, "
                "\"sparse_mb\": %.3f, \"sim_tiles\": %d, \"clock\": \"thread CPU time, 1 thread\"", t[0], t[1], t[2], t[3],
                fl_sim_substeps(&p, 1.0f / 60), mt, (size_t)((w + 7) / 8) * (size_t)((h + 7) / 8) * (size_t)n,
                fl_sparse_maps_bytes(s) / 1048576.0, fl_sim_grid_tiles(g));
        fprintf(o, ", \"compose_sparse_read_ms\": %.4f, \"compose_sparse_pool_ms\": %.4f, \"compose_sparse_pool_min_ms\": %.4f, "
                "\"pool_threads\": %d, \"pool_clock\": \"wall\"", floor_ms, tw ? tw[tw_n / 2] : 0.0, tw ? tw[0] : 0.0, nthreads);
        free(tw);
        displace_kernels(o, pkg, lod, E, w, h, reps * 4);
        fprintf(o, "}");
        fprintf(stderr, "kernels: compose dense %.3f ms, sparse %.3f ms (its bytes read alone %.3f ms); sim sub-step dense %.3f ms, "
                "tiles %.3f ms\n", t[0], t[1], floor_ms, t[2], t[3]);
    }
    fl_sparse_maps_free(s);
    fl_sim_grid_free(g);
    for (int k = 0; k < 3; k++) free(D[k]);
    free(maps), free(reg), free(cov), free(chart), free(wt), free(E);
}

static int run_json(fl_package *pkg, fl_gl_context *ctx, const char *path, int frames, int w, int h, int half, int threads,
                    int lod, int cpu_only, int quality)
{
    FILE *o = fopen(path, "w");
    if (!o) { fprintf(stderr, "facelib-bench: cannot write %s\n", path); return 1; }
    int mw, mh, lods = fl_package_lod_count(pkg);
    if (lod < 0) lod += lods;
    if (lod < 0 || lod >= lods) lod = 0;
    fl_package_map_size(pkg, &mw, &mh);
    fl_mesh_view m;
    fl_package_lod(pkg, lod, &m);
    fl_threads *probe = NULL;
    fl_threads_create(threads, &probe);
    int nthreads = fl_threads_count(probe);
    fl_threads_destroy(probe);
    fprintf(o, "{\"package\": \"%s\", \"lod\": %d, \"vertices\": %u, \"triangles\": %u, \"maps\": %d, \"map_size\": [%d, %d], "
            "\"viewport\": [%d, %d], \"threads\": %d, \"quality\": %d, \"readback\": %s, \"readback_latency_frames\": %d, \"compose_quantised\": %s, \"context\": \"%s\", \"paths\": {", fl_package_name(pkg), lod,
            m.vertex_count, m.index_count / 3, fl_package_map_count(pkg), mw, mh, w, h, nthreads, quality,
            bench_pixels ? "true" : "false", bench_pixels && !bench_sync_read ? 1 : 0, bench_quantised ? "true" : "false", fl_gl_context_description(ctx));
    static const char *names[3] = {"live", "held", "rest"};
    int rc = 0;
    for (int cpu = 1; cpu >= (cpu_only ? 1 : 0) && !rc; cpu--) {
        fprintf(o, "%s\"%s\": {", cpu ? "" : ", ", cpu ? "cpu" : "gl");
        for (int sc = 0; sc < 3 && !rc; sc++) {
            fl_face_options opt = {0};
            opt.cpu = cpu, opt.half = half, opt.simulate = 1, opt.keep_pixels = 1, opt.threads = threads;
            opt.compose_quantised = bench_quantised;
            fl_face *face = NULL;
            fl_status st = fl_face_create(pkg, &opt, &face);
            if (!st) st = fl_face_set_lod(face, lod);
            if (!st && quality >= 0) {
                fl_render_options ro;
                fl_render_default_options(&ro);
                ro.quality = quality;
                st = fl_face_set_render(face, &ro);
            }
            fl_view view;
            scenario_result r;
            if (!st) {
                fl_face_view_default(face, w, h, 0.0f, &view);
                st = scenario(face, ctx, &view, sc, frames, &r);
            }
            if (st) {
                fprintf(stderr, "facelib-bench: %s\n", fl_last_error());
                rc = 1;
            } else {
                fprintf(o, "%s\"%s\": ", sc ? ", " : "", names[sc]);
                json_stats(o, &r);
                fprintf(stderr, "%s %-4s: %.3f ms per frame (%.1f fps), process CPU %.3f ms\n", cpu ? "cpu" : "gl ",
                        names[sc], r.frame_ms, 1000.0 / r.frame_ms, r.frame_proc_ms);
            }
            fl_face_destroy(face);
        }
        fprintf(o, "}");
    }
    /* the peer on the same vertices */
    float *shapes = NULL, *rest = NULL;
    uint32_t nv = 0;
    if (!rc && !vertex_shapes(pkg, ctx, lod, &shapes, &rest, &nv)) {
        int n = fl_package_map_count(pkg);
        float *outp = malloc(sizeof(float) * nv * 3);
        double c_proc = 0, c_ms = peer_c(shapes, rest, n, nv, frames < 50 ? 50 : frames, outp, &c_proc);
        fprintf(o, "}, \"peer\": {\"c_loop_ms\": %.4f, \"c_loop_proc_ms\": %.4f, \"shapes\": %d, \"vertices\": %u, "
                "\"shapes_file\": \"%s.shapes.f32\"}", c_ms, c_proc, n, nv, path);
        fprintf(stderr, "peer: plain C blend loop %.3f ms (%d shapes x %u vertices)\n", c_ms, n, nv);
        char sp[4096];
        snprintf(sp, sizeof sp, "%s.shapes.f32", path);
        FILE *s = fopen(sp, "wb");
        if (s) {
            fwrite(shapes, sizeof(float), (size_t)n * nv * 3, s);
            fclose(s);
        }
        free(outp);
    } else {
        fprintf(o, "}, \"peer\": null");
    }
    free(shapes), free(rest);
    if (!rc) kernels(o, pkg, lod, 5, threads);
    fprintf(o, ", \"peak_rss_mb\": %.2f, \"package_cpu_mb\": %.3f}\n", peak_rss_mb(), fl_package_cpu_bytes(pkg) / 1048576.0);
    fclose(o);
    return rc;
}

#endif /* FL_BENCH_SCENARIOS_H */
