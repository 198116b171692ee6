/* fl_stats.c: per-stage timing (CPU clock always, GL_TIME_ELAPSED queries for GL passes, read late)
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
    GLuint q[FL_STAGE_COUNT][FL_STATS_LAG];
    memcpy(q, a->query, sizeof q);
    memset(a, 0, sizeof *a);   /* (results in flight are dropped: their queries are reused) */
    memcpy(a->query, q, sizeof q);
    a->gpu_bytes = g, a->cpu_bytes = c, a->textures = t, a->buffers = b;   /* memory survives a reset */
    a->running = -1;
}

static void add(double v, long n, double *sum, double *mn, double *mx)
{
    *sum += v;
    if (n == 1 || v < *mn) *mn = v;
    if (n == 1 || v > *mx) *mx = v;
}

/* stage s's ended query read longest ago (-1: none) */
static int oldest(const fl_stats_acc *a, int s)
{
    int k = -1;
    for (int i = 0; i < FL_STATS_LAG; i++)
        if (a->query_seq[s][i] && (k < 0 || a->query_seq[s][i] < a->query_seq[s][k])) k = i;
    return k;
}

/* Read stage s's ended queries, oldest first: while their results are there, or (wait) up to `wait`. */
static void collect(fl_stats_acc *a, int s, int wait)
{
    for (int k; (k = oldest(a, s)) >= 0;) {
        if (wait > 0) wait--;
        else {
            GLint ready = 0;
            flgl.GetQueryObjectiv(a->query[s][k], GL_QUERY_RESULT_AVAILABLE, &ready);
            if (!ready) return;
        }
        GLuint64 ns = 0;
        flgl.GetQueryObjectui64v(a->query[s][k], GL_QUERY_RESULT, &ns);
        a->query_seq[s][k] = 0;
        /* The GL's time cannot exceed the wall time from the query's begin to its result; a
         * larger figure is a driver artefact (llvmpipe's first query reports ~2e12 ns). */
        double gpu_ms = (double)ns * 1e-6, span = fl_clock_ms() - a->query_begun[s][k];
        fl_stage_acc *st = &a->stage[s];
        if (gpu_ms <= span * 1.05 + 0.05) {
            st->gpu_count++;
            add(gpu_ms, st->gpu_count, &st->gpu_sum, &st->gpu_min, &st->gpu_max);
        }
    }
}

void fl_stats_begin(fl_stats_acc *a, fl_stage s, int gl)
{
    a->running = (int)s;
    a->running_gl = gl && flgl.loaded;
    if (a->running_gl) {
        int k = 0;
        collect(a, s, 0);
        while (k < FL_STATS_LAG && a->query_seq[s][k]) k++;
        if (k == FL_STATS_LAG) collect(a, s, 1), k = 0;   /* all in flight: wait for the oldest */
        while (a->query_seq[s][k]) k++;
        if (!a->query[s][k]) flgl.GenQueries(1, &a->query[s][k]);
        a->running_query = k;
        a->query_begun[s][k] = fl_clock_ms();
        flgl.BeginQuery(GL_TIME_ELAPSED, a->query[s][k]);
    }
    a->started = fl_clock_ms();
    a->started_proc = proc_ms();
}

void fl_stats_end(fl_stats_acc *a)
{
    if (a->running < 0) return;
    fl_stage_acc *s = &a->stage[a->running];
    if (a->running_gl) {
        flgl.EndQuery(GL_TIME_ELAPSED);
        /* submitted now (no wait): the GL starts on the stage, and its timer ends with the stage,
         * not when a later stage's draw makes the driver submit (llvmpipe holds work until then) */
        flgl.Flush();
        a->query_seq[a->running][a->running_query] = ++a->seq;
    }
    double wall = fl_clock_ms() - a->started;
    s->proc_sum += proc_ms() - a->started_proc;
    s->count++;
    add(wall, s->count, &s->cpu_sum, &s->cpu_min, &s->cpu_max);
    a->running = -1;
}

void fl_stats_release(fl_stats_acc *a)
{
    for (int i = 0; i < FL_STAGE_COUNT; i++)
        for (int k = 0; k < FL_STATS_LAG; k++)
            if (a->query[i][k] && flgl.loaded) flgl.DeleteQueries(1, &a->query[i][k]);
    memset(a->query, 0, sizeof a->query);
    memset(a->query_seq, 0, sizeof a->query_seq);
}

void fl_stats_export(fl_stats_acc *a, fl_stats *out)
{
    for (int i = 0; i < FL_STAGE_COUNT && flgl.loaded && a->running < 0; i++) collect(a, i, FL_STATS_LAG);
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
