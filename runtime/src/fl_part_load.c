/* fl_part_load.c: the package's parts as loaded (their glb and texture files, read after the
 * manifest named them), the accessors of facelib.h's Parts section, and the CPU reference of
 * a part's current matrix (rest placement, then the jaw's rotation or the gaze). */
#include "fl_internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

fl_status fl_parts_load(fl_package *p)
{
    for (int i = 0; i < p->part_count; i++) {
        fl_part *q = &p->parts[i];
        char *abs = NULL, what[300];
        uint8_t *data = NULL;
        size_t len = 0;
        fl_status st = fl_resolve_path(p->dir, q->file, &abs);
        if (st == FL_OK)
            st = fl_read_file(abs, FL_MAX_FILE_BYTES, &data, &len);
        snprintf(what, sizeof what, "%s (part %s)", abs ? abs : q->file, q->name);
        if (st == FL_OK)
            st = fl_glb_parse(data, len, what, &q->mesh);
        free(data);
        free(abs);
        abs = NULL;
        if (st == FL_OK && q->texture_file) {
            if ((st = fl_resolve_path(p->dir, q->texture_file, &abs)) == FL_OK)
                st = fl_image_read(abs, &q->texture.w, &q->texture.h, &q->texture.rgba);
            free(abs);
        }
        if (st != FL_OK)
            return st;
    }
    return FL_OK;
}

void fl_parts_free(fl_package *p)
{
    for (int i = 0; i < p->part_count; i++) {
        fl_part *q = &p->parts[i];
        fl_lod_clear(&q->mesh);
        free(q->name), free(q->file), free(q->texture_file), free(q->texture.rgba);
    }
    free(p->parts);
    free(p->materials);
    p->parts = NULL, p->materials = NULL, p->part_count = p->material_count = 0;
}

int fl_package_part_count(const fl_package *p) { return p ? p->part_count : 0; }

fl_status fl_package_part_info(const fl_package *p, int i, fl_part_info *out)
{
    if (!p || !out || i < 0 || i >= p->part_count)
        return fl_fail(FL_E_ARGUMENT, "fl_package_part_info: part %d outside 0..%d", i, p ? p->part_count - 1 : -1);
    const fl_part *q = &p->parts[i];
    out->name = q->name, out->kind = q->kind, out->material = q->material, out->follows = q->follows;
    memcpy(out->matrix, q->matrix, sizeof q->matrix);
    /* the eye's side from where it sits: the subject's left is +X (the manifest's axes) */
    out->side = q->kind == FL_PART_EYE ? (q->matrix[12] > 0.0f ? 1 : 0) : -1;
    return FL_OK;
}

fl_status fl_package_part_mesh(const fl_package *p, int i, fl_mesh_view *out)
{
    if (!p || !out || i < 0 || i >= p->part_count)
        return fl_fail(FL_E_ARGUMENT, "fl_package_part_mesh: part %d outside 0..%d", i, p ? p->part_count - 1 : -1);
    const fl_lod *l = &p->parts[i].mesh;
    memset(out, 0, sizeof *out);
    out->vertex_count = l->vertex_count, out->index_count = l->index_count;
    out->positions = l->positions, out->normals = l->normals, out->tangents = l->tangents;
    out->uv0 = l->uv0, out->uv1 = l->uv1, out->deform_uv = l->uv0, out->deform = l->deform;
    out->indices = l->indices;
    return FL_OK;
}

fl_status fl_package_jaw(const fl_package *p, fl_jaw *out)
{
    if (!p || !out)
        return fl_fail(FL_E_ARGUMENT, "fl_package_jaw: NULL argument");
    *out = p->jaw;
    return FL_OK;
}

int fl_package_material_count(const fl_package *p) { return p ? p->material_count : 0; }

fl_part_material fl_package_material(const fl_package *p, int i, int *side, float centre[3], float colour[3])
{
    if (!p || i < 0 || i >= p->material_count) {
        if (side) *side = -1;
        return FL_MAT_SKIN;
    }
    if (side) *side = p->materials[i].side;
    if (centre) memcpy(centre, p->materials[i].centre, sizeof p->materials[i].centre);
    if (colour) memcpy(colour, p->materials[i].colour, sizeof p->materials[i].colour);
    return p->materials[i].material;
}

/* ---- CPU reference of the matrices -------------------------------------------------------- */
static void mul4(const float a[16], const float b[16], float out[16])   /* column-major a·b */
{
    float r[16];
    for (int c = 0; c < 4; c++)
        for (int row = 0; row < 4; row++) {
            float s = 0.0f;
            for (int k = 0; k < 4; k++) s += a[k * 4 + row] * b[c * 4 + k];
            r[c * 4 + row] = s;
        }
    memcpy(out, r, sizeof r);
}

void fl_gaze_rotation(float yaw_deg, float pitch_deg, float R[9])
{
    /* R = Ry(yaw)·Rx(−pitch): +Z turns to (sin y cos p, sin p, cos y cos p) */
    float y = yaw_deg * 3.14159265358979f / 180.0f, p = pitch_deg * 3.14159265358979f / 180.0f;
    float cy = cosf(y), sy = sinf(y), cp = cosf(p), sp = sinf(p);
    const float r[9] = {cy, 0.0f, -sy,              /* column 0: R·x */
                        -sy * sp, cp, -cy * sp,     /* column 1: R·y */
                        sy * cp, sp, cy * cp};      /* column 2: R·z */
    memcpy(R, r, sizeof r);
}

/* Rotation by `deg` about unit `axis` through `pivot`, as a column-major 4x4 (Rodrigues). */
static void rotation_about(const float axis[3], const float pivot[3], float deg, float out[16])
{
    float a = deg * 3.14159265358979f / 180.0f, c = cosf(a), s = sinf(a), t = 1.0f - c;
    float x = axis[0], y = axis[1], z = axis[2];
    float R[9] = {t * x * x + c, t * x * y + s * z, t * x * z - s * y,
                  t * x * y - s * z, t * y * y + c, t * y * z + s * x,
                  t * x * z + s * y, t * y * z - s * x, t * z * z + c};
    memset(out, 0, 16 * sizeof(float));
    for (int col = 0; col < 3; col++)
        for (int row = 0; row < 3; row++) out[col * 4 + row] = R[col * 3 + row];
    for (int row = 0; row < 3; row++) {   /* p − R·p */
        float rp = R[row] * pivot[0] + R[3 + row] * pivot[1] + R[6 + row] * pivot[2];
        out[12 + row] = pivot[row] - rp;
    }
    out[15] = 1.0f;
}

void fl_part_matrix(const fl_part_info *part, const fl_jaw *jaw, float jaw_weight, float yaw_deg, float pitch_deg,
                    float out[16])
{
    memcpy(out, part->matrix, 16 * sizeof(float));
    if (part->follows == FL_FOLLOW_GAZE) {
        float R[9], M[16] = {0};
        fl_gaze_rotation(yaw_deg, pitch_deg, R);
        for (int col = 0; col < 3; col++)
            for (int row = 0; row < 3; row++) M[col * 4 + row] = R[col * 3 + row];
        M[15] = 1.0f;
        mul4(part->matrix, M, out);   /* turn in the part's own frame, about its origin */
    } else if (part->follows == FL_FOLLOW_JAW && jaw && jaw->has) {
        float J[16];
        rotation_about(jaw->axis, jaw->pivot, jaw_weight * jaw->angle_deg, J);
        mul4(J, part->matrix, out);
    }
}
