/* fl_displace_simd.h: the CPU displacement's AVX2 kernels (fl_displace_avx2.c), private to
 * libfacelib, the same bits as fl_displace.c's plain C. Positions: vertices [v0, v1), returning
 * where it stopped (v0 when AVX2 is not there); the C code does the rest. */
#ifndef FL_DISPLACE_SIMD_H
#define FL_DISPLACE_SIMD_H

#include "facelib.h"

/* The frame the maps displace vertex v in (facelib.h: disp_normals / disp_tangents, NULL = the
 * shading frame's arrays) */
static inline const float *fl_disp_normal(const fl_mesh_view *m, size_t v)
{
    return (m->disp_normals ? m->disp_normals : m->normals) + 3 * v;
}
static inline const float *fl_disp_tangent(const fl_mesh_view *m, size_t v)
{
    return (m->disp_tangents ? m->disp_tangents : m->tangents) + 4 * v;
}

int fl_displace_avx2_usable(void);   /* this CPU runs AVX2 (and the library was built for x86-64) */
uint32_t fl_displace_avx2_positions(const fl_mesh_view *m, int w, int h, const float *map, uint32_t v0, uint32_t v1, float *pos);
/* the displaced ring sums (ring_normal of each ring over the positions pos) of rings [g0, g1), 4 floats each */
void fl_displace_avx2_ring_sums(const fl_mesh_view *m, const fl_displace_rings *r, const float *pos, uint32_t g0, uint32_t g1,
                                float *sums);
/* normals of vertices [v0, v1) from those sums and the rest normals, returning where it stopped (the C code does the rest) */
uint32_t fl_displace_avx2_normals(const fl_mesh_view *m, const fl_displace_rings *r, const float *sums, uint32_t v0, uint32_t v1,
                                  float *nrm);

#endif /* FL_DISPLACE_SIMD_H */
