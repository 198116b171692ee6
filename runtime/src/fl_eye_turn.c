/* fl_eye_turn.c: a model's own eyeballs turned by the gaze. The bake records each eyeball's
 * centre (a sphere through its sclera outside the cornea) and rest axis in
 * geometry.materials; lod 0's _MATERIAL says which vertices are which eye. The turn is a
 * rigid rotation about the centre (fl_own_eye_matrix, the CPU reference); the CPU path
 * applies it to its displaced vertices here, the GL path in displace.vert (u_eye_turn). */
#include "fl_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static void cross(const float a[3], const float b[3], float o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1], o[1] = a[2] * b[0] - a[0] * b[2], o[2] = a[0] * b[1] - a[1] * b[0];
}

static int normalize(float v[3])
{
    float l = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (!(l > 1e-6f)) return 0;
    v[0] /= l, v[1] /= l, v[2] /= l;
    return 1;
}

fl_status fl_package_own_eye(const fl_package *pkg, int side, fl_own_eye *out)
{
    if (!pkg || !out || side < 0 || side > 1)
        return fl_fail(FL_E_ARGUMENT, "fl_package_own_eye: NULL argument or side %d (0 right, 1 left)", side);
    memset(out, 0, sizeof *out);
    for (int i = 0; i < pkg->material_count; i++) {
        const fl_model_material *m = &pkg->materials[i];
        if (m->side != side || !m->has_centre) continue;
        float z[3], up[3], x[3], y[3];
        if (m->has_axis) memcpy(z, m->axis, sizeof z);
        else fl_axis_vector(pkg->forward, z);
        fl_axis_vector(pkg->up, up);
        cross(up, z, x);
        if (!normalize(x) || !normalize(z)) continue;   /* an axis along up: no frame (the reader keeps it unit) */
        cross(z, x, y);
        memcpy(out->centre, m->centre, sizeof out->centre);
        out->radius = m->radius;
        memcpy(out->frame, x, 12), memcpy(out->frame + 3, y, 12), memcpy(out->frame + 6, z, 12);
        out->has = 1;
        return FL_OK;
    }
    return FL_OK;
}

void fl_own_eye_matrix(const fl_own_eye *eye, float yaw_deg, float pitch_deg, float out[16])
{
    memset(out, 0, 16 * sizeof(float));
    out[0] = out[5] = out[10] = out[15] = 1.0f;
    if (!eye || !eye->has) return;
    /* R = F·G·Fᵀ (G the gaze in the eye's frame F), about the centre: p' = c + R(p − c) */
    float G[9], FG[9];
    fl_gaze_rotation(yaw_deg, pitch_deg, G);
    const float *F = eye->frame;
    for (int col = 0; col < 3; col++)
        for (int row = 0; row < 3; row++)
            FG[3 * col + row] = F[row] * G[3 * col] + F[3 + row] * G[3 * col + 1] + F[6 + row] * G[3 * col + 2];
    for (int col = 0; col < 3; col++)
        for (int row = 0; row < 3; row++)   /* (FG·Fᵀ)[row][col] = Σ_k FG[row][k] F[col][k] */
            out[4 * col + row] = FG[row] * F[col] + FG[3 + row] * F[3 + col] + FG[6 + row] * F[6 + col];
    const float *c = eye->centre;
    for (int row = 0; row < 3; row++)
        out[12 + row] = c[row] - (out[row] * c[0] + out[4 + row] * c[1] + out[8 + row] * c[2]);
}

fl_status fl_eye_turn_sides(const fl_package *pkg, const fl_mesh_view *m, float **out)
{
    *out = NULL;
    int any = 0;
    for (int i = 0; i < pkg->material_count; i++) any |= pkg->materials[i].side >= 0 && pkg->materials[i].has_centre;
    if (!m->material || !any) return FL_OK;
    float *side1 = calloc(m->vertex_count ? m->vertex_count : 1, sizeof(float));
    if (!side1) return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory (eye vertices)");
    for (uint32_t v = 0; v < m->vertex_count; v++) {
        int k = (int)m->material[v];
        if (k >= 0 && k < pkg->material_count && pkg->materials[k].has_centre && pkg->materials[k].side >= 0)
            side1[v] = (float)(1 + pkg->materials[k].side);
    }
    *out = side1;
    return FL_OK;
}

void fl_eye_turn_cpu(uint32_t n, const float *side1, const float turn[32], float *pos, float *nrm)
{
    if (!side1) return;
    for (uint32_t v = 0; v < n; v++) {
        if (!(side1[v] > 0.5f)) continue;
        const float *M = turn + 16 * (side1[v] > 1.5f);
        float p[3], q[3];
        memcpy(p, pos + 3 * v, sizeof p), memcpy(q, nrm + 3 * v, sizeof q);
        for (int r = 0; r < 3; r++) {
            pos[3 * v + r] = M[r] * p[0] + M[4 + r] * p[1] + M[8 + r] * p[2] + M[12 + r];
            nrm[3 * v + r] = M[r] * q[0] + M[4 + r] * q[1] + M[8 + r] * q[2];
        }
    }
}
