/* test_own_eyes.c: a model's own eyeballs (ICT-FaceKit's sclera and iris) turn with the gaze
 * (issue 11), under OSMesa.
 * - the manifest's eyeballs: a centre and a unit rest axis per side (fl_package_own_eye);
 * - fl_face_set_gaze turns each eyeball's iris centre (its pupil's vertices) to the
 *   requested yaw/pitch in the eye's frame, rigidly about the centre, on the CPU path and the
 *   GL path (displace.vert, transform feedback), whose vertices match;
 * - fl_face_look_at aims both eyes at a point;
 * - looking up 20° the lids follow (eyeLookUp) and the pupil stays in view. */
#include "facelib.h"
#include "fl_test.h"

#define PI 3.14159265358979

static fl_package *pkg;
static fl_face *gl_face, *cpu_face;
static fl_own_eye eye[2];

static double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* which lod-0 vertices are the pupil of eye e: its eye material coloured black */
static unsigned char *iris_of(const fl_mesh_view *m, int e)
{
    unsigned char *in = calloc(m->vertex_count, 1);
    for (uint32_t v = 0; v < m->vertex_count && m->material; v++) {
        int side = -1;
        float colour[3];
        in[v] = fl_package_material(pkg, (int)m->material[v], &side, NULL, colour) == FL_MAT_EYE && side == e &&
                colour[0] < 0.1f;
    }
    return in;
}

/* the iris's centroid direction from the centre, as yaw/pitch in the eye's frame */
static void iris_angles(const float *pos, uint32_t n, const unsigned char *in, int e, double out[2])
{
    double s[3] = {0, 0, 0}, local[3];
    for (uint32_t v = 0; v < n; v++)
        if (in[v])
            for (int k = 0; k < 3; k++) s[k] += pos[3 * v + k] - eye[e].centre[k];
    for (int k = 0; k < 3; k++) {
        const float *ax = eye[e].frame + 3 * k;
        double a[3] = {ax[0], ax[1], ax[2]};
        local[k] = dot3(s, a);
    }
    double len = sqrt(dot3(local, local));
    out[0] = atan2(local[0], local[2]) * 180 / PI, out[1] = asin(local[1] / len) * 180 / PI;
}

static void test_the_manifest_has_both_eyeballs(void)
{
    for (int e = 0; e < 2; e++) {
        CHECK_STATUS(fl_package_own_eye(pkg, e, &eye[e]), FL_OK);
        CHECK_MSG(eye[e].has, "side %d: no own eyeball", e);
        const float *z = eye[e].frame + 6, *x = eye[e].frame;
        CHECK_NEAR(z[0] * z[0] + z[1] * z[1] + z[2] * z[2], 1.0, 1e-5);
        CHECK_NEAR(x[0] * z[0] + x[1] * z[1] + x[2] * z[2], 0.0, 1e-5);
        CHECK(z[2] > 0.9f && eye[e].radius > 1.0f && eye[e].radius < 2.0f);   /* forward, cm */
    }
    CHECK(eye[0].centre[0] < 0 && eye[1].centre[0] > 0);   /* right eye at −X */
    CHECK_STATUS(fl_package_own_eye(pkg, 2, &eye[1]), FL_E_ARGUMENT);
    fl_package_own_eye(pkg, 1, &eye[1]);
}

static int is_own_eye(const fl_mesh_view *m, uint32_t v)
{
    int side = -1;
    return m->material && fl_package_material(pkg, (int)m->material[v], &side, NULL, NULL) != FL_MAT_SKIN && side >= 0;
}

/* the largest change of an eyeball vertex's distance to its eye's centre, rest to pos */
static double centre_distance_change(const fl_mesh_view *m, const float *pos)
{
    double worst = 0;
    for (uint32_t v = 0; v < m->vertex_count; v++) {
        int side = -1;
        if (!is_own_eye(m, v)) continue;
        fl_package_material(pkg, (int)m->material[v], &side, NULL, NULL);
        const float *c = eye[side].centre;
        double r0 = 0, r1 = 0;
        for (int k = 0; k < 3; k++) r0 += pow(m->positions[3 * v + k] - c[k], 2), r1 += pow(pos[3 * v + k] - c[k], 2);
        worst = fmax(worst, fabs(sqrt(r1) - sqrt(r0)));
    }
    return worst;
}

static void test_gaze_turns_the_own_iris(void)
{
    static const float gaze[][2] = {{0, 0}, {25, 0}, {-30, 0}, {0, 20}, {0, -15}, {18, 12}};
    fl_mesh_view m;
    fl_package_lod(pkg, 0, &m);
    float *pos = malloc((size_t)m.vertex_count * 12), *nrm = malloc((size_t)m.vertex_count * 12);
    float *gpos = malloc((size_t)m.vertex_count * 12), *gnrm = malloc((size_t)m.vertex_count * 12);
    unsigned char *iris[2] = {iris_of(&m, 0), iris_of(&m, 1)};
    double rest[2][2] = {{0, 0}, {0, 0}}, worst = 0, worst_gl = 0, worst_rigid = 0;
    for (size_t g = 0; g < sizeof gaze / sizeof gaze[0]; g++) {
        CHECK_STATUS(fl_face_set_gaze(cpu_face, -1, gaze[g][0], gaze[g][1]), FL_OK);
        CHECK_STATUS(fl_face_set_gaze(gl_face, -1, gaze[g][0], gaze[g][1]), FL_OK);
        CHECK_STATUS(fl_face_displaced(cpu_face, pos, nrm), FL_OK);
        CHECK_STATUS(fl_face_displaced(gl_face, gpos, gnrm), FL_OK);
        for (int e = 0; e < 2; e++)
            for (int path = 0; path < 2; path++) {   /* CPU, GL */
                double a[2];
                iris_angles(path ? gpos : pos, m.vertex_count, iris[e], e, a);
                if (g == 0 && !path) rest[e][0] = a[0], rest[e][1] = a[1];
                /* the pupil's centroid at rest sits on the axis to within its mesh's
                 * asymmetry (0.7°): the requested turn is measured from there */
                double err = hypot(a[0] - rest[e][0] - gaze[g][0], a[1] - rest[e][1] - gaze[g][1]);
                worst = fmax(worst, err);
                CHECK_MSG(err < 0.1, "eye %d %s gaze %g,%g: iris at %.3f,%.3f (rest %.3f,%.3f)", e, path ? "GL" : "CPU",
                          gaze[g][0], gaze[g][1], a[0], a[1], rest[e][0], rest[e][1]);
                if (g == 0) CHECK_MSG(hypot(a[0], a[1]) < 1.5, "eye %d: iris %.3f,%.3f off its axis at rest", e, a[0], a[1]);
            }
        worst_rigid = fmax(worst_rigid, centre_distance_change(&m, pos));
        for (uint32_t v = 0; v < m.vertex_count; v++)
            if (is_own_eye(&m, v))
                for (int k = 0; k < 3; k++) worst_gl = fmax(worst_gl, fabs(gpos[3 * v + k] - pos[3 * v + k]));
    }
    /* the turn alone, lids held: no map moves an eyeball vertex, so the distance to the centre is
     * kept to rounding */
    double worst_held = 0;
    fl_face_set_lids_follow_gaze(cpu_face, 0);
    for (size_t g = 0; g < sizeof gaze / sizeof gaze[0]; g++) {
        CHECK_STATUS(fl_face_set_gaze(cpu_face, -1, gaze[g][0], gaze[g][1]), FL_OK);
        CHECK_STATUS(fl_face_displaced(cpu_face, pos, nrm), FL_OK);
        worst_held = fmax(worst_held, centre_distance_change(&m, pos));
    }
    fl_face_set_lids_follow_gaze(cpu_face, 1);
    printf("own eyes: iris-centre turn error worst %.4f degrees over %d gazes x 2 eyes, CPU and GL (rest %.3f,%.3f / %.3f,%.3f); "
           "distance to the centre kept to %.2e cm with the lids held, %.2e cm with the lids following; GL vs CPU "
           "vertices %.2e cm (radius %.3f)\n", worst, (int)(sizeof gaze / sizeof gaze[0]), rest[0][0], rest[0][1],
           rest[1][0], rest[1][1], worst_held, worst_rigid, worst_gl, eye[0].radius);
    CHECK(worst_held < 1e-4 * eye[0].radius);
    /* the lid shapes the gaze adds (eyeLook*) move no eyeball vertex in ICT's targets, and the
     * texel fit's membrane stays inside each UV chart (raster.TexelFit labels): a lid's values no
     * longer leak into the iris's texels next to it (1.5e-4 cm before, 1.9e-6 cm now), so the
     * bound is rounding's again, as with the lids held */
    CHECK(worst_rigid < 1e-4 * eye[0].radius);
    CHECK_MSG(worst_gl < 1e-4 * eye[0].radius, "GL vs CPU eye vertices differ by %g", worst_gl);
    /* a point straight ahead of the left eye: it looks back at rest, the right eye turns in */
    const float *c = eye[1].centre, *z = eye[1].frame + 6;
    float q[3] = {c[0] + 40 * z[0], c[1] + 40 * z[1], c[2] + 40 * z[2]};
    CHECK_STATUS(fl_face_look_at(cpu_face, q), FL_OK);
    CHECK_STATUS(fl_face_displaced(cpu_face, pos, nrm), FL_OK);
    double a[2], b[2];
    iris_angles(pos, m.vertex_count, iris[1], 1, a);
    iris_angles(pos, m.vertex_count, iris[0], 0, b);
    printf("look at 40 cm ahead of the left eye: left iris %.3f,%.3f, right iris %.3f,%.3f degrees\n", a[0], a[1], b[0], b[1]);
    CHECK(hypot(a[0] - rest[1][0], a[1] - rest[1][1]) < 0.5);
    CHECK(b[0] - rest[0][0] > 5.0);   /* the right eye turns toward the subject's left */
    fl_face_set_gaze(cpu_face, -1, 0, 0), fl_face_set_gaze(gl_face, -1, 0, 0);
    free(pos), free(nrm), free(gpos), free(gnrm), free(iris[0]), free(iris[1]);
}

/* Pupil pixels of the left eye in a close-up at gaze (0, pitch) on the GL face: dark pixels
 * within 0.5 r (projected) of where the pupil's vertices land. */
enum { W = 192, H = 192 };
static fl_gl_context *ctx;
static int pupil_pixels(float pitch, const fl_mesh_view *m, const unsigned char *pupil, uint8_t *rgba)
{
    fl_face_set_gaze(gl_face, -1, 0, pitch);
    float *pos = malloc((size_t)m->vertex_count * 12), *nrm = malloc((size_t)m->vertex_count * 12);
    fl_face_displaced(gl_face, pos, nrm);
    double s[3] = {0, 0, 0}, n = 0;
    for (uint32_t v = 0; v < m->vertex_count; v++)
        if (pupil[v]) s[0] += pos[3 * v], s[1] += pos[3 * v + 1], s[2] += pos[3 * v + 2], n++;
    free(pos), free(nrm);
    fl_view view;
    double px[2], clip[4];
    fl_test_close_up(gl_face, W, H, eye[1].centre, 6.0f, &view, px);
    for (int r = 0; r < 4; r++)
        clip[r] = view.mvp[r] * s[0] / n + view.mvp[4 + r] * s[1] / n + view.mvp[8 + r] * s[2] / n + view.mvp[12 + r];
    double rad = fabs(view.mvp[0]) * eye[1].radius / clip[3] * 0.5 * W;
    fl_gl_context_bind_target(ctx);
    fl_gl_clear(0.5f, 0.5f, 0.5f);
    fl_face_draw(gl_face, &view);
    fl_gl_context_read_rgba(ctx, rgba);
    return fl_test_dark_pixels(rgba, W, H, (clip[0] / clip[3] * 0.5 + 0.5) * W, (0.5 - clip[1] / clip[3] * 0.5) * H,
                               0.5 * rad, 20);
}

static void test_lids_follow_the_gaze(void)
{
    CHECK_MSG(fl_package_find_map(pkg, "eyeLookUp_L") >= 0, "ICT-FaceKit has eyeLookUp_L");
    fl_mesh_view m;
    fl_package_lod(pkg, 0, &m);
    unsigned char *pupil = iris_of(&m, 1);
    uint8_t *rgba = malloc((size_t)W * H * 4);
    fl_render_options ro;
    fl_render_default_options(&ro);
    ro.quality = 0;
    fl_face_set_render(gl_face, &ro);
    int rest = pupil_pixels(0, &m, pupil, rgba), on = pupil_pixels(20, &m, pupil, rgba);
    fl_face_set_lids_follow_gaze(gl_face, 0);
    int off = pupil_pixels(20, &m, pupil, rgba);
    fl_face_set_lids_follow_gaze(gl_face, 1);
    printf("ICT lids: pupil pixels at rest %d; looking up 20 degrees %d with the lids following (%.0f%%), %d without "
           "(%.0f%%)\n", rest, on, 100.0 * on / rest, off, 100.0 * off / rest);
    CHECK_MSG(rest > 50 && on > 0.6 * rest && on >= off, "looking up: %d of %d pupil pixels (%d without)", on, rest, off);
    fl_face_set_gaze(gl_face, -1, 0, 0);
    free(rgba), free(pupil);
}

int main(void)
{
    pkg = fl_test_load_package("ict.facepkg");
    if (!pkg) return FL_TEST_REPORT();
    fl_status st = fl_gl_context_create(FL_GL_OSMESA, W, H, &ctx);
    CHECK_STATUS(st, FL_OK);
    fl_face_options gl = {0}, cpu = {0};
    gl.keep_pixels = 1, cpu.cpu = 1;
    if (!st) st = fl_face_create(pkg, &gl, &gl_face);
    if (!st) st = fl_face_create(pkg, &cpu, &cpu_face);
    CHECK_STATUS(st, FL_OK);
    if (!st) {
        RUN(test_the_manifest_has_both_eyeballs);
        RUN(test_gaze_turns_the_own_iris);
        RUN(test_lids_follow_the_gaze);
    }
    fl_face_destroy(cpu_face);
    fl_face_destroy(gl_face);
    fl_gl_context_destroy(ctx);
    fl_package_free(pkg);
    return FL_TEST_REPORT();
}
