/* fl_gaze_lids.c: the lids follow the gaze. A real upper lid rides on the cornea: looking up
 * raises it, looking down lowers it, so the lid covers the iris as at rest and the pupil stays
 * in view. The face's own shapes do it, added to the weights it composes (fl_face.c
 * compose_into), per eye, the first shape the package has (S = _R for eye 0, the subject's
 * right, _L for eye 1), by the weight w added at pitch p:
 *   looking up:   eyeLookUp_S, else eyeWide_S:  w = r·sin p / D   (D: the map's largest
 *                     displacement, the lid margin's; r: the eyeball's radius: the margin moves
 *                     as far as the top of the iris; ICT-FaceKit 1.42 at 20°)
 *                 else eyeBlink_S:              w = −sin p      (extrapolated back: the lid
 *                     opens wider; the default face's only lid shape: 0.34 cm at 20°, the
 *                     top of its iris moves 0.46 cm)
 *   looking down: eyeLookDown_S:                w = r·sin|p| / D
 *                 else eyeBlink_S:              w = 0.75·sin|p| (it closes the lower lid too)
 * w is held within FL_LID_MAX_WEIGHT. tests/runtime/test_parts.c and test_own_eyes.c measure
 * the pupil in view at +20° on the default face and on ICT-FaceKit. */
#include "fl_internal.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fl_gaze_lids.h"

#define FL_LID_MAX_WEIGHT 1.5f

/* gain 0: r / D (the shape follows the iris); else a fixed weight per sin p */
static const struct { const char *shape; float gain; } UP[] = {{"eyeLookUp", 0}, {"eyeWide", 0}, {"eyeBlink", -1.0f}};
static const struct { const char *shape; float gain; } DOWN[] = {{"eyeLookDown", 0}, {"eyeBlink", 0.75f}};

/* the eyeball radius of eye e: the model's own, else the generated part's scale; 0 = no eye */
static float eye_radius(const fl_package *pkg, int e)
{
    fl_own_eye own;
    if (!fl_package_own_eye(pkg, e, &own) && own.has) return own.radius;
    for (int i = 0; i < fl_package_part_count(pkg); i++) {
        fl_part_info info;
        if (fl_package_part_info(pkg, i, &info) || info.follows != FL_FOLLOW_GAZE || info.side != e) continue;
        const float *m = info.matrix;
        return sqrtf(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
    }
    return 0.0f;
}

static void pick(const fl_package *pkg, int e, const char *shape, float gain, float r, int *map, float *out)
{
    char name[32];
    snprintf(name, sizeof name, "%s_%c", shape, e ? 'L' : 'R');
    int m = fl_package_find_map(pkg, name);
    fl_map_info info;
    if (m < 0 || fl_package_map_info(pkg, m, &info)) return;
    if (gain == 0.0f && !(info.max_displacement > 0.0f)) return;
    *map = m;
    *out = gain != 0.0f ? gain : r / info.max_displacement;
}

void fl_gaze_lids_init(fl_gaze_lids *g, const fl_package *pkg)
{
    memset(g, 0, sizeof *g);
    g->on = 1;
    for (int e = 0; e < 2; e++) {
        float r = eye_radius(pkg, e);
        g->map[e][0] = g->map[e][1] = -1;
        for (size_t k = 0; k < sizeof UP / sizeof UP[0] && g->map[e][0] < 0 && r > 0.0f; k++)
            pick(pkg, e, UP[k].shape, UP[k].gain, r, &g->map[e][0], &g->gain[e][0]);
        for (size_t k = 0; k < sizeof DOWN / sizeof DOWN[0] && g->map[e][1] < 0 && r > 0.0f; k++)
            pick(pkg, e, DOWN[k].shape, DOWN[k].gain, r, &g->map[e][1], &g->gain[e][1]);
    }
}

int fl_gaze_lids_active(const fl_gaze_lids *g)
{
    return g->on && (g->map[0][0] >= 0 || g->map[0][1] >= 0 || g->map[1][0] >= 0 || g->map[1][1] >= 0);
}

int fl_gaze_lids_apply(const fl_gaze_lids *g, const float gaze[2][2], int n, const float *in, float *out)
{
    if (!fl_gaze_lids_active(g) || (gaze[0][1] == 0.0f && gaze[1][1] == 0.0f)) return 0;
    memcpy(out, in, sizeof(float) * (size_t)n);
    for (int e = 0; e < 2; e++) {
        float pitch = gaze[e][1];
        int dir = pitch < 0.0f, m = g->map[e][dir];
        float w = sinf(fabsf(pitch) * 3.14159265f / 180.0f) * g->gain[e][dir];
        if (m >= 0 && m < n) out[m] += fmaxf(-FL_LID_MAX_WEIGHT, fminf(FL_LID_MAX_WEIGHT, w));
    }
    return 1;
}
