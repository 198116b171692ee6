/* fl_threads.h: the worker pool behind fl_threads (facelib.h), private to libfacelib.
 * fl_threads_run splits items [0, n) into chunks of `grain` that the caller and the workers
 * take in turn; every item is computed the same way whichever thread takes it, so a stage
 * gives the same bits on any thread count. */
#ifndef FL_THREADS_H
#define FL_THREADS_H

#include "facelib.h"

typedef void (*fl_task_fn)(void *ctx, int begin, int end);   /* items [begin, end) */
void fl_threads_run(fl_threads *t, int n, int grain, fl_task_fn fn, void *ctx); /* NULL t: on the caller */

/* The CPU stages' threaded variants (same bits as the plain references on any thread count). */
/* fl_interp_cpu on the output tiles of s (every key is zero elsewhere: composed from s) */
void fl_interp_sparse(const fl_sparse_maps *s, const float *const keys[4], const float c[4], fl_threads *t, float *out_rgba);
/* fl_compose_sparse with one kernel (0 plain C, 1 AVX2 + F16C, 2 AVX-512), on the caller; 0 where the CPU
 * lacks it (tests compare the kernels) */
int fl_compose_sparse_kernel(const fl_sparse_maps *s, const float *weights, float *out_rgba, int which);
/* 1: this CPU has the quantised layout's fast kernel (AVX-512); else it would run plain C, slower than the halves' SIMD */
int fl_compose_quantised_fast(void);
/* the face's sparse maps: the exact halves, or where asked (fl_face_options.compose_quantised) and the CPU has
 * the kernel, quantised within FL_COMPOSE_TOLERANCE of each map's max_displacement */
fl_status fl_sparse_maps_for_face(const fl_package *pkg, int w, int h, int n, const float *const *maps, const int *regions,
                                  int quantised, fl_sparse_maps **out);
/* 1: fl_sim_grid_step runs the plain C step (fl_sim_step_cpu's bits); 0: the AVX-512 step (its F rounds differently) */
int fl_sim_fast_step_exact(void);
/* fl_displace_cpu over vertex ranges; ring_sum: the caller's scratch, 4 floats per ring (rings->group_count),
 * or NULL for the plain C normals (the same bits, slower) */
void fl_displace_cpu_threads(const fl_mesh_view *mesh, const fl_displace_rings *rings, int w, int h, const float *map_rgba,
                             float *out_pos, float *out_nrm, float *ring_sum, fl_threads *t);

#endif /* FL_THREADS_H */
