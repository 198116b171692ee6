/* fl_parts.h: the face's part state (fl_parts.c), private to libfacelib: the gaze per eye
 * and the current matrix of every part (rest placement, then the jaw's rotation or the
 * gaze: fl_part_matrix, the CPU reference). fl_face.c forwards its part calls here; the
 * parts pass (fl_pass_parts.c) draws at the matrices it is handed through fl_frame. */
#ifndef FL_PARTS_H
#define FL_PARTS_H
#include "fl_internal.h"

typedef struct fl_face_parts {
    const fl_package *pkg;
    float gaze[2][2];       /* per eye (0 the subject's right, 1 left): yaw, pitch, degrees */
    fl_own_eye own[2];      /* the model's own eyeballs (fl_eye_turn.c), .has = 0 where none */
    int off;                /* 1: not drawn */
} fl_face_parts;
void fl_face_parts_init(fl_face_parts *fp, const fl_package *pkg);
fl_status fl_face_parts_gaze(fl_face_parts *fp, int eye, float yaw_deg, float pitch_deg);
fl_status fl_face_parts_look_at(fl_face_parts *fp, const float point[3]);
fl_status fl_face_parts_matrix(const fl_face_parts *fp, int part, float jaw_weight, float out[16]);
/* the own eyeballs' turns (right, left; 16 each) into out; 0 when the model has none */
int fl_face_parts_eye_turns(const fl_face_parts *fp, float out[32]);
/* every part's matrix into out (16 each, FL_MAX_PARTS at most); returns the count, 0 when off */
int fl_face_parts_matrices(const fl_face_parts *fp, float jaw_weight, float *out);
#endif /* FL_PARTS_H */
