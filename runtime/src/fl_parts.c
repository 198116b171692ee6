/* fl_parts.c: the face's part state: gaze per eye, look-at, and each part's current matrix
 * (fl_part_matrix in fl_part_load.c is the CPU reference the tests check pictures against). */
#include "fl_parts.h"

#include <math.h>
#include <string.h>

#define FL_GAZE_LIMIT 60.0f

void fl_face_parts_init(fl_face_parts *fp, const fl_package *pkg)
{
    memset(fp, 0, sizeof *fp);
    fp->pkg = pkg;
    for (int e = 0; e < 2; e++) fl_package_own_eye(pkg, e, &fp->own[e]);
}

/* yaw, pitch (degrees, within the limit) that turn the frame's +Z toward d (model space) */
static fl_status aim(fl_face_parts *fp, int side, const float frame[9], const float d[3])
{
    float l[3];   /* d in the eye's own frame: the columns of frame are its axes */
    for (int k = 0; k < 3; k++) l[k] = frame[3 * k] * d[0] + frame[3 * k + 1] * d[1] + frame[3 * k + 2] * d[2];
    float len = sqrtf(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
    if (!(len > 0.0f)) return fl_fail(FL_E_ARGUMENT, "fl_face_look_at: the point is the eye's centre");
    float yaw = atan2f(l[0], l[2]) * 180.0f / 3.14159265f, pitch = asinf(l[1] / len) * 180.0f / 3.14159265f;
    fp->gaze[side][0] = fmaxf(-FL_GAZE_LIMIT, fminf(FL_GAZE_LIMIT, yaw));
    fp->gaze[side][1] = fmaxf(-FL_GAZE_LIMIT, fminf(FL_GAZE_LIMIT, pitch));
    return FL_OK;
}

fl_status fl_face_parts_gaze(fl_face_parts *fp, int eye, float yaw, float pitch)
{
    if (eye < -1 || eye > 1 || !(fabsf(yaw) <= FL_GAZE_LIMIT) || !(fabsf(pitch) <= FL_GAZE_LIMIT))
        return fl_fail(FL_E_ARGUMENT, "fl_face_set_gaze: eye %d (-1, 0, 1), yaw %g, pitch %g (|angle| <= %g degrees)",
                       eye, yaw, pitch, FL_GAZE_LIMIT);
    for (int e = 0; e < 2; e++)
        if (eye < 0 || eye == e) fp->gaze[e][0] = yaw, fp->gaze[e][1] = pitch;
    return FL_OK;
}

fl_status fl_face_parts_look_at(fl_face_parts *fp, const float q[3])
{
    for (int i = 0; i < fl_package_part_count(fp->pkg); i++) {
        fl_part_info info;
        fl_package_part_info(fp->pkg, i, &info);
        if (info.follows != FL_FOLLOW_GAZE) continue;
        /* the direction in the eye's own frame (an override may have turned its matrix) */
        const float *m = info.matrix;
        float d[3] = {q[0] - m[12], q[1] - m[13], q[2] - m[14]}, frame[9];
        for (int k = 0; k < 3; k++) {
            float len = sqrtf(m[4 * k] * m[4 * k] + m[4 * k + 1] * m[4 * k + 1] + m[4 * k + 2] * m[4 * k + 2]);
            for (int r = 0; r < 3; r++) frame[3 * k + r] = len > 0.0f ? m[4 * k + r] / len : 0.0f;
        }
        fl_status st = aim(fp, info.side < 0 ? 0 : info.side, frame, d);
        if (st) return st;
    }
    for (int e = 0; e < 2; e++) {
        if (!fp->own[e].has) continue;
        const float *c = fp->own[e].centre;
        float d[3] = {q[0] - c[0], q[1] - c[1], q[2] - c[2]};
        fl_status st = aim(fp, e, fp->own[e].frame, d);
        if (st) return st;
    }
    return FL_OK;
}

int fl_face_parts_eye_turns(const fl_face_parts *fp, float out[32])
{
    for (int e = 0; e < 2; e++) fl_own_eye_matrix(&fp->own[e], fp->gaze[e][0], fp->gaze[e][1], out + 16 * e);
    return fp->own[0].has || fp->own[1].has;
}

fl_status fl_face_parts_matrix(const fl_face_parts *fp, int i, float jaw_weight, float out[16])
{
    fl_part_info info;
    fl_status st = fl_package_part_info(fp->pkg, i, &info);
    if (st) return st;
    fl_jaw jaw;
    fl_package_jaw(fp->pkg, &jaw);
    int e = info.side < 0 ? 0 : info.side;
    fl_part_matrix(&info, &jaw, jaw_weight, fp->gaze[e][0], fp->gaze[e][1], out);
    return FL_OK;
}

int fl_face_parts_matrices(const fl_face_parts *fp, float jaw_weight, float *out)
{
    if (fp->off) return 0;
    int n = fl_package_part_count(fp->pkg);
    for (int i = 0; i < n; i++) fl_face_parts_matrix(fp, i, jaw_weight, out + 16 * i);
    return n;
}
