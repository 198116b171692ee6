/* fl_stats.c: per-stage timing (CPU clock always, GL_TIME_ELAPSED queries for GL passes)
 * and the face's memory accounting, as fl_face_stats reports them (paper §8). */
#define _POSIX_C_SOURCE 200809L
#include "fl_gl.h"

#include <string.h>
#include <time.h>

static const char *const stage_names[FL_STAGE_COUNT] = {"compose", "interp", "sim", "displace", "draw",
                                                            "shadow", "irradiance", "blur", "wrinkles", "parts"};

double fl_clock_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

/* CPU time of every thread of the process (the library's workers and the GL driver's) */
static double proc_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

void fl_stats_init(fl_stats_acc *a)
{
    size_t g = a->gpu_bytes, c = a->cpu_bytes;
    int t = a->textures, b = a->buffers;
    GLuint q[FL_STAGE_COUNT];
    memcpy(q, a->query, sizeof q);
    memset(a, 0, sizeof *a);
    memcpy(a->query, q, sizeof q);
    a->gpu_bytes = g, a->cpu_bytes = c, a->textures = t, a->buffers = b;   /* memory survives a reset */
    a->running = -1;
}

void fl_stats_begin(fl_stats_acc *a, fl_stage s, int gl)
{
    a->running = (int)s;
    a->running_gl = gl && flgl.loaded;
    if (a->running_gl) {
        if (!a->query[s]) flgl.GenQueries(1, &a->query[s]);
        flgl.BeginQuery(GL_TIME_ELAPSED, a->query[s]);
    }
    a->started = fl_clock_ms();
    a->started_proc = proc_ms();
}

static void add(double v, long n, double *sum, double *mn, double *mx)
{
    *sum += v;
    if (n == 1 || v < *mn) *mn = v;
    if (n == 1 || v > *mx) *mx = v;
}

void fl_stats_end(fl_stats_acc *a)
{
    if (a->running < 0) return;
    fl_stage_acc *s = &a->stage[a->running];
    double gpu_ms = -1.0;
    if (a->running_gl) {
        flgl.EndQuery(GL_TIME_ELAPSED);
        GLuint64 ns = 0;
        flgl.GetQueryObjectui64v(a->query[a->running], GL_QUERY_RESULT, &ns);   /* waits for the GPU */
        gpu_ms = (double)ns * 1e-6;
    }
    double wall = fl_clock_ms() - a->started;
    s->proc_sum += proc_ms() - a->started_proc;
    /* We wait for the result inside the stage, so GPU time cannot exceed the wall time; a
     * larger figure is a driver artefact (llvmpipe's first query reports ~2e12 ns). */
    if (gpu_ms >= 0.0 && gpu_ms <= wall * 1.05 + 0.05) {
        s->gpu_count++;
        add(gpu_ms, s->gpu_count, &s->gpu_sum, &s->gpu_min, &s->gpu_max);
    }
    s->count++;
    add(wall, s->count, &s->cpu_sum, &s->cpu_min, &s->cpu_max);
    a->running = -1;
}

void fl_stats_release(fl_stats_acc *a)
{
    for (int i = 0; i < FL_STAGE_COUNT; i++)
        if (a->query[i] && flgl.loaded) flgl.DeleteQueries(1, &a->query[i]);
    memset(a->query, 0, sizeof a->query);
}

void fl_stats_export(const fl_stats_acc *a, fl_stats *out)
{
    memset(out, 0, sizeof *out);
    for (int i = 0; i < FL_STAGE_COUNT; i++) {
        const fl_stage_acc *s = &a->stage[i];
        fl_stage_stats *o = &out->stage[i];
        o->name = stage_names[i];
        o->count = s->count;
        if (s->count) {
            o->cpu_avg_ms = s->cpu_sum / (double)s->count;
            o->cpu_min_ms = s->cpu_min, o->cpu_max_ms = s->cpu_max;
            o->proc_avg_ms = s->proc_sum / (double)s->count;
        }
        if (s->gpu_count) {
            o->gpu_avg_ms = s->gpu_sum / (double)s->gpu_count;
            o->gpu_min_ms = s->gpu_min, o->gpu_max_ms = s->gpu_max;
        }
    }
    out->gpu_bytes = a->gpu_bytes, out->cpu_bytes = a->cpu_bytes;
    out->textures = a->textures, out->buffers = a->buffers;
}
