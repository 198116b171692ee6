/* fl_gaze_lids.h: the lids follow the gaze (fl_gaze_lids.c), private to libfacelib. */
#ifndef FL_GAZE_LIDS_H
#define FL_GAZE_LIDS_H
#include "fl_internal.h"

typedef struct fl_gaze_lids {
    int on;                 /* fl_face_set_lids_follow_gaze */
    int map[2][2];          /* per eye (0 right, 1 left): the map for looking up, down; -1 none */
    float gain[2][2];       /* weight per sin(pitch) */
} fl_gaze_lids;
void fl_gaze_lids_init(fl_gaze_lids *g, const fl_package *pkg);
int fl_gaze_lids_active(const fl_gaze_lids *g);   /* on, and the package has a lid shape */
/* out = in (n weights) + the lid shapes' weights for this gaze (yaw, pitch per eye); returns
 * 0 (out untouched) when nothing is added */
int fl_gaze_lids_apply(const fl_gaze_lids *g, const float gaze[2][2], int n, const float *in, float *out);
#endif /* FL_GAZE_LIDS_H */
