/* fl_threads.c: a small persistent worker pool for the CPU stages (compose, skin sim,
 * displacement). Workers sleep on a condition variable between jobs; a job hands out chunks
 * through an atomic counter and the caller works too, so a 1-thread pool is a plain loop. */
#define _POSIX_C_SOURCE 200809L
#include "fl_threads.h"
#include "fl_internal.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <unistd.h>

#define FL_THREADS_MAX 64

struct fl_threads {
    int count;                    /* threads working on a job, the caller included */
    pthread_t worker[FL_THREADS_MAX];
    pthread_mutex_t lock;
    pthread_cond_t wake, done;
    long generation;              /* bumped per job; workers wait for a new one */
    int busy;                     /* workers still inside the current job */
    int quit;
    /* the current job */
    fl_task_fn fn;
    void *ctx;
    int n, grain;
    atomic_int next;
};

static void work(fl_threads *t)
{
    for (;;) {
        int b = atomic_fetch_add(&t->next, t->grain);
        if (b >= t->n) return;
        int e = b + t->grain < t->n ? b + t->grain : t->n;
        t->fn(t->ctx, b, e);
    }
}

static void *worker_main(void *arg)
{
    fl_threads *t = arg;
    long seen = 0;
    pthread_mutex_lock(&t->lock);
    for (;;) {
        while (!t->quit && t->generation == seen) pthread_cond_wait(&t->wake, &t->lock);
        if (t->quit) break;
        seen = t->generation;
        pthread_mutex_unlock(&t->lock);
        work(t);
        pthread_mutex_lock(&t->lock);
        if (--t->busy == 0) pthread_cond_signal(&t->done);
    }
    pthread_mutex_unlock(&t->lock);
    return NULL;
}

fl_status fl_threads_create(int n, fl_threads **out)
{
    if (!out || n < 0) return fl_fail(FL_E_ARGUMENT, "fl_threads_create: bad arguments");
    *out = NULL;
    if (n == 0) {
        long cores = sysconf(_SC_NPROCESSORS_ONLN);
        n = cores > 0 ? (int)cores : 1;
    }
    if (n > FL_THREADS_MAX) n = FL_THREADS_MAX;
    fl_threads *t = calloc(1, sizeof *t);
    if (!t) return fl_fail(FL_E_NOMEM, "fl_threads_create: out of memory");
    pthread_mutex_init(&t->lock, NULL);
    pthread_cond_init(&t->wake, NULL);
    pthread_cond_init(&t->done, NULL);
    t->count = 1;
    for (int i = 1; i < n; i++) {
        if (pthread_create(&t->worker[i - 1], NULL, worker_main, t)) break;   /* fewer threads, still correct */
        t->count++;
    }
    *out = t;
    return FL_OK;
}

void fl_threads_destroy(fl_threads *t)
{
    if (!t) return;
    pthread_mutex_lock(&t->lock);
    t->quit = 1;
    pthread_cond_broadcast(&t->wake);
    pthread_mutex_unlock(&t->lock);
    for (int i = 0; i + 1 < t->count; i++) pthread_join(t->worker[i], NULL);
    pthread_mutex_destroy(&t->lock);
    pthread_cond_destroy(&t->wake);
    pthread_cond_destroy(&t->done);
    free(t);
}

int fl_threads_count(const fl_threads *t) { return t ? t->count : 1; }

void fl_threads_run(fl_threads *t, int n, int grain, fl_task_fn fn, void *ctx)
{
    if (n <= 0) return;
    if (grain < 1) grain = 1;
    if (!t || t->count == 1 || n <= grain) {
        fn(ctx, 0, n);
        return;
    }
    pthread_mutex_lock(&t->lock);
    t->fn = fn, t->ctx = ctx, t->n = n, t->grain = grain;
    atomic_store(&t->next, 0);
    t->busy = t->count - 1;
    t->generation++;
    pthread_cond_broadcast(&t->wake);
    pthread_mutex_unlock(&t->lock);
    work(t);
    pthread_mutex_lock(&t->lock);
    while (t->busy > 0) pthread_cond_wait(&t->done, &t->lock);
    pthread_mutex_unlock(&t->lock);
}
