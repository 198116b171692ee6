/* test_parts.c: the library's parts on the default face (issue 11), under OSMesa.
 * - gaze: fl_face_set_gaze turns each eyeball's cornea apex (the iris centre) to the
 *   requested direction (CPU matrices), and the rendered pupil lands where the CPU matrices
 *   project it (GL vs CPU);
 * - jaw: with jawOpen the lower teeth's matrix moves the chin's neutral vertices onto the
 *   face's own displaced vertices (GL transform feedback), the upper teeth stay;
 * - parts off draws no part; bad gaze angles are refused;
 * - the parts cast shadows: an eyeball moved in front of the brow shadows the skin where a ray
 *   toward the key light meets it (the analytic sphere), nowhere else. */
#include "facelib.h"
#include "fl_internal.h"   /* test_parts_cast_shadows moves a part in the loaded package */
#include "fl_test.h"

#define PI 3.14159265358979


static int find_part(const fl_package *pkg, const char *name)
{
    for (int i = 0; i < fl_package_part_count(pkg); i++) {
        fl_part_info info;
        if (!fl_package_part_info(pkg, i, &info) && !strcmp(info.name, name)) return i;
    }
    return -1;
}

static void apply(const float m[16], const double p[3], double out[3])
{
    for (int r = 0; r < 3; r++) out[r] = m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r];
}

/* the part-space point of an eye mesh furthest along +Z: the cornea apex, the iris centre */
static void apex_of(const fl_package *pkg, int part, double apex[3])
{
    fl_mesh_view m;
    fl_package_part_mesh(pkg, part, &m);
    uint32_t best = 0;
    for (uint32_t v = 1; v < m.vertex_count; v++)
        if (m.positions[3 * v + 2] > m.positions[3 * best + 2]) best = v;
    for (int k = 0; k < 3; k++) apex[k] = m.positions[3 * best + k];
}

static fl_package *pkg;
static fl_gl_context *ctx;
static fl_face *face;
enum { W = 256, H = 256 };

static void test_gaze_turns_the_iris_centre(void)
{
    static const float gaze[][2] = {{25, 0}, {-30, 0}, {0, 20}, {0, -15}, {18, 12}};
    const char *eyes[2] = {"eye_right", "eye_left"};
    double worst = 0.0;
    for (int e = 0; e < 2; e++) {
        int i = find_part(pkg, eyes[e]);
        CHECK_MSG(i >= 0, "no part %s", eyes[e]);
        if (i < 0) continue;
        double apex[3], c[3], o[3] = {0, 0, 0};
        apex_of(pkg, i, apex);
        for (size_t g = 0; g < sizeof gaze / sizeof gaze[0]; g++) {
            CHECK_STATUS(fl_face_set_gaze(face, -1, gaze[g][0], gaze[g][1]), FL_OK);
            float M[16];
            CHECK_STATUS(fl_face_part_matrix(face, i, M), FL_OK);
            double a[3];
            apply(M, apex, a), apply(M, o, c);
            double d[3] = {a[0] - c[0], a[1] - c[1], a[2] - c[2]}, len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            double y = gaze[g][0] * PI / 180, p = gaze[g][1] * PI / 180;
            double want[3] = {sin(y) * cos(p), sin(p), cos(y) * cos(p)};
            double dot = (d[0] * want[0] + d[1] * want[1] + d[2] * want[2]) / len;
            double err = acos(dot > 1 ? 1 : dot) * 180 / PI;
            worst = err > worst ? err : worst;
            CHECK_MSG(err < 0.01, "%s gaze %g,%g: iris centre off by %.4f degrees", eyes[e], gaze[g][0], gaze[g][1], err);
        }
    }
    printf("gaze: worst iris-centre direction error %.5f degrees over 5 gazes x 2 eyes\n", worst);
    CHECK_STATUS(fl_face_set_gaze(face, -1, 75, 0), FL_E_ARGUMENT);
    CHECK_STATUS(fl_face_set_gaze(face, 2, 0, 0), FL_E_ARGUMENT);
    fl_face_set_gaze(face, -1, 0, 0);
}

/* Render a close-up of one eye and find the pupil: the darkest blob near the eye. */
static void render_eye(int part, float zoom, uint8_t *rgba, fl_view *view)
{
    float M[16], centre[3];
    double px[2];
    fl_face_part_matrix(face, part, M);
    memcpy(centre, M + 12, sizeof centre);
    /* the highlight still clips the pupil's lower edge: the centroid sits ~3 px high */
    fl_test_close_up(face, W, H, centre, zoom, view, px);
    fl_gl_context_bind_target(ctx);
    fl_gl_clear(0.5f, 0.5f, 0.5f);
    fl_face_draw(face, view);
    fl_gl_context_read_rgba(ctx, rgba);
}

/* The left eye's part, its iris centre (apex) and a picture for its close-ups, rendered at
 * quality 0: no shadows (the lids' shadow on the ball would read as pupil); -1 if none. */
static int eye_close_ups(double apex[3], uint8_t **rgba)
{
    int i = find_part(pkg, "eye_left");
    if (i < 0) return -1;
    apex_of(pkg, i, apex);
    *rgba = malloc((size_t)W * H * 4);
    fl_render_options ro;
    fl_render_default_options(&ro);
    ro.quality = 0;
    fl_face_set_render(face, &ro);
    return i;
}

static void eye_close_ups_done(uint8_t *rgba)
{
    fl_render_options ro;
    fl_render_default_options(&ro);
    fl_face_set_render(face, &ro);
    fl_face_set_gaze(face, -1, 0, 0);
    free(rgba);
}

static void test_rendered_pupil_follows_the_gaze(void)
{
    double apex[3];
    uint8_t *rgba;
    int i = eye_close_ups(apex, &rgba);
    if (i < 0) return;
    /* across only (pitch moves the lids too: test_lids_follow_the_gaze; the matrices' pitch is
     * checked in test_gaze_turns_the_iris_centre) */
    static const float gaze[][2] = {{0, 0}, {25, 0}, {-25, 0}};
    double worst = 0.0, rest_gl[2] = {0, 0}, rest_cpu[2] = {0, 0};
    for (size_t g = 0; g < sizeof gaze / sizeof gaze[0]; g++) {
        fl_face_set_gaze(face, -1, gaze[g][0], gaze[g][1]);
        fl_view view;
        render_eye(i, 5.0f, rgba, &view);
        float M[16];
        fl_face_part_matrix(face, i, M);
        double a[3], c3[3], o[3] = {0, 0, 0}, clip[4], cc[4];
        apply(M, apex, a), apply(M, o, c3);
        for (int r = 0; r < 4; r++) {
            clip[r] = view.mvp[r] * a[0] + view.mvp[4 + r] * a[1] + view.mvp[8 + r] * a[2] + view.mvp[12 + r];
            cc[r] = view.mvp[r] * c3[0] + view.mvp[4 + r] * c3[1] + view.mvp[8 + r] * c3[2] + view.mvp[12 + r];
        }
        double px = (clip[0] / clip[3] * 0.5 + 0.5) * W, py = (0.5 - clip[1] / clip[3] * 0.5) * H;   /* row 0 top */
        /* the pupil's pixels (black) within 0.6 of the eyeball's projected radius of the
         * apex: not the shadowed gap between ball and lids at the corners; */
        double rx = fabs(view.mvp[0] * M[0] / cc[3]) * 0.5 * W, win = 0.6 * rx;
        /* the pupil's extent (its bounding box: a highlight inside it does not move that) */
        double x0 = W, x1 = -1, y0 = H, y1 = -1, n = 0;
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++) {
                const uint8_t *q = rgba + 4 * ((size_t)y * W + x);
                if (hypot(x + 0.5 - px, y + 0.5 - py) < win && q[0] + q[1] + q[2] < 3 * 12)
                    x0 = fmin(x0, x), x1 = fmax(x1, x), y0 = fmin(y0, y), y1 = fmax(y1, y), n++;
            }
        double sx = 0.5 * (x0 + x1) * n, sy = 0.5 * (y0 + y1) * n;   /* = centre × n, as below */
        CHECK_MSG(n > 20, "gaze %g,%g: no pupil pixels", gaze[g][0], gaze[g][1]);
        if (n <= 20) continue;
        double gx = sx / n + 0.5, gy = sy / n + 0.5;
        if (g == 0) rest_gl[0] = gx, rest_gl[1] = gy, rest_cpu[0] = px, rest_cpu[1] = py;
        double err;
        if (g == 0) err = hypot(gx - px, gy - py);
        else {   /* away from rest the lids clip the pupil's edge: compare the motion, to 35% */
            double mg[2] = {gx - rest_gl[0], gy - rest_gl[1]}, mc[2] = {px - rest_cpu[0], py - rest_cpu[1]};
            err = hypot(mg[0] - mc[0], mg[1] - mc[1]) / hypot(mc[0], mc[1]);
            CHECK_MSG(mg[0] * mc[0] + mg[1] * mc[1] > 0, "gaze %g,%g: the pupil moved the wrong way", gaze[g][0], gaze[g][1]);
        }
        printf("gaze %+5.1f,%+5.1f: pupil (%.1f, %.1f) px, CPU apex (%.1f, %.1f) px, %d px; eyeball radius %.1f px; %s %.2f\n",
               gaze[g][0], gaze[g][1], gx, gy, px, py, (int)n, rx, g ? "motion error (fraction)" : "offset px", err);
        if (g == 0) CHECK_MSG(err < 4.0, "rest: pupil %.2f px from where the CPU matrices put it", err);
        else CHECK_MSG(err < 0.35, "gaze %g,%g: pupil motion off by %.0f%% of the CPU's", gaze[g][0], gaze[g][1], 100 * err);
        worst = g ? fmax(worst, err) : worst;
        if (g == 1) CHECK(px > W / 2 + 10);   /* yaw > 0: toward the subject's left = the picture's right */
        if (g == 2) CHECK(px < W / 2 - 10);
    }
    printf("gaze: rendered pupil motion vs the CPU apex's, worst %.0f%% at %dx%d (zoom 5)\n", 100 * worst, W, H);
    eye_close_ups_done(rgba);
}

/* The pupil's visible pixels in an eye close-up at gaze (0, pitch): dark pixels within 0.6 of
 * the eyeball's projected radius of where the CPU matrices put the iris centre. */
static int pupil_pixels(int part, const double apex[3], float pitch, uint8_t *rgba)
{
    fl_face_set_gaze(face, -1, 0, pitch);
    fl_view view;
    render_eye(part, 5.0f, rgba, &view);
    float M[16];
    fl_face_part_matrix(face, part, M);
    double a[3], clip[4];
    apply(M, apex, a);
    for (int r = 0; r < 4; r++) clip[r] = view.mvp[r] * a[0] + view.mvp[4 + r] * a[1] + view.mvp[8 + r] * a[2] + view.mvp[12 + r];
    double rx = fabs(view.mvp[0] * M[0] / clip[3]) * 0.5 * W;
    return fl_test_dark_pixels(rgba, W, H, (clip[0] / clip[3] * 0.5 + 0.5) * W, (0.5 - clip[1] / clip[3] * 0.5) * H, 0.6 * rx, 12);
}

/* Looking up the upper lid rises with the eye (the default face's eyeBlink extrapolated back),
 * looking down it falls: the pupil stays in view at +20°, and the lid vertices move that way. */
static void test_lids_follow_the_gaze(void)
{
    double apex[3];
    uint8_t *rgba;
    int i = eye_close_ups(apex, &rgba);
    if (i < 0) return;
    int rest = pupil_pixels(i, apex, 0, rgba), up_on = pupil_pixels(i, apex, 20, rgba);
    fl_face_set_lids_follow_gaze(face, 0);
    int up_off = pupil_pixels(i, apex, 20, rgba);
    fl_face_set_lids_follow_gaze(face, 1);
    printf("lids: pupil pixels at rest %d; looking up 20 degrees %d with the lids following (%.0f%%), %d without (%.0f%%)\n",
           rest, up_on, 100.0 * up_on / rest, up_off, 100.0 * up_off / rest);
    CHECK_MSG(up_on > 0.6 * rest && up_on > up_off, "looking up: %d of %d pupil pixels (%d without)", up_on, rest, up_off);
    /* the lid vertices: up raises, down lowers what the gaze moves */
    fl_mesh_view m;
    fl_package_lod(pkg, 0, &m);
    float *on = malloc((size_t)m.vertex_count * 12), *off = malloc((size_t)m.vertex_count * 12);
    float *nrm = malloc((size_t)m.vertex_count * 12);
    for (int s = -1; s <= 1; s += 2) {
        fl_face_set_gaze(face, -1, 0, 20.0f * s);
        fl_face_displaced(face, on, nrm);
        fl_face_set_lids_follow_gaze(face, 0);
        fl_face_displaced(face, off, nrm);
        fl_face_set_lids_follow_gaze(face, 1);
        double dy = 0, most = 0;
        for (uint32_t v = 0; v < m.vertex_count; v++)
            if (fabs(on[3 * v + 1] - off[3 * v + 1]) > fabs(most)) most = on[3 * v + 1] - off[3 * v + 1];
        dy = most;
        fl_part_info info;
        fl_package_part_info(pkg, i, &info);
        double r = sqrt(info.matrix[0] * info.matrix[0] + info.matrix[1] * info.matrix[1] + info.matrix[2] * info.matrix[2]);
        printf("lids: looking %s 20 degrees moves a lid vertex by %+.3f in y (eyeball radius %.3f, r sin 20 = %.3f)\n",
               s > 0 ? "up" : "down", dy, r, r * sin(20 * PI / 180));
        CHECK_MSG(dy * s > 0.1 * r, "looking %s: the lid moved %g", s > 0 ? "up" : "down", dy);
    }
    eye_close_ups_done(rgba);
    free(on), free(off), free(nrm);
}

static void invert_affine(const float m[16], double out[12])  /* rows of [A⁻¹ | −A⁻¹t] */
{
    double a = m[0], b = m[4], c = m[8], d = m[1], e = m[5], f = m[9], g = m[2], h = m[6], k = m[10];
    double det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g);
    double I[9] = {(e * k - f * h) / det, (c * h - b * k) / det, (b * f - c * e) / det,
                   (f * g - d * k) / det, (a * k - c * g) / det, (c * d - a * f) / det,
                   (d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det};
    for (int r = 0; r < 3; r++) {
        for (int q = 0; q < 3; q++) out[4 * r + q] = I[3 * r + q];
        out[4 * r + 3] = -(I[3 * r] * m[12] + I[3 * r + 1] * m[13] + I[3 * r + 2] * m[14]);
    }
}

static void test_lower_teeth_follow_the_jaw_map(void)
{
    int lower = find_part(pkg, "teeth_lower"), upper = find_part(pkg, "teeth_upper");
    fl_jaw jaw;
    fl_package_jaw(pkg, &jaw);
    CHECK(lower >= 0 && upper >= 0 && jaw.has);
    if (lower < 0 || upper < 0 || !jaw.has) return;
    fl_mesh_view m;
    fl_package_lod(pkg, 0, &m);
    float *pos = malloc((size_t)m.vertex_count * 12), *nrm = malloc((size_t)m.vertex_count * 12);
    float *w = calloc((size_t)fl_face_weight_count(face), sizeof(float));
    static const float weights[] = {1.0f, 0.5f};
    for (int t = 0; t < 2; t++) {
        w[jaw.map] = weights[t];
        fl_face_set_weights(face, w);
        CHECK_STATUS(fl_face_update(face, 0.0f), FL_OK);
        CHECK_STATUS(fl_face_displaced(face, pos, nrm), FL_OK);
        fl_part_info li, ui;
        fl_package_part_info(pkg, lower, &li), fl_package_part_info(pkg, upper, &ui);
        float ML[16], MU[16];
        fl_face_part_matrix(face, lower, ML), fl_face_part_matrix(face, upper, MU);
        double inv[12], most = 0, se = 0, emax = 0;
        invert_affine(li.matrix, inv);
        for (uint32_t v = 0; v < m.vertex_count; v++) {
            double dv = 0;
            for (int k = 0; k < 3; k++) dv += pow(pos[3 * v + k] - m.positions[3 * v + k], 2);
            most = fmax(most, sqrt(dv));
        }
        /* the chin in front of and below the lower teeth (within 0.3 arch widths of the
         * midline, under the incisal edge, in front of the molars): the bone the teeth sit in */
        double s = li.matrix[0];
        int n = 0;
        for (uint32_t v = 0; v < m.vertex_count; v++) {
            const float *q = m.positions + 3 * v;
            if (fabs(q[0] - li.matrix[12]) > 0.3 * s || q[1] > li.matrix[13] - 0.25 * s || q[1] < li.matrix[13] - 0.6 * s ||
                q[2] < li.matrix[14] - 0.3 * s)
                continue;
            double p[3] = {q[0], q[1], q[2]}, local[3], moved[3];
            for (int r = 0; r < 3; r++) local[r] = inv[4 * r] * p[0] + inv[4 * r + 1] * p[1] + inv[4 * r + 2] * p[2] + inv[4 * r + 3];
            apply(ML, local, moved);
            double e = 0;
            for (int k = 0; k < 3; k++) e += pow(moved[k] - pos[3 * v + k], 2);
            /* a blend shape moves along the chord, the teeth along the arc: at weight w they part
             * by the gap between the arc's point and the chord's at the vertex's distance ρ
             * from the axis, which is taken off (exactly 0 at w = 0 and w = 1) */
            double rel[3] = {p[0] - jaw.pivot[0], p[1] - jaw.pivot[1], p[2] - jaw.pivot[2]};
            double along = rel[0] * jaw.axis[0] + rel[1] * jaw.axis[1] + rel[2] * jaw.axis[2], rho2 = 0;
            for (int k = 0; k < 3; k++) rho2 += pow(rel[k] - along * jaw.axis[k], 2);
            double th = jaw.angle_deg * PI / 180, wt = weights[t];
            double arc_chord = sqrt(rho2) * sqrt(pow(cos(wt * th) - (1 - wt + wt * cos(th)), 2) + pow(sin(wt * th) - wt * sin(th), 2));
            double ex = fabs(sqrt(e) - arc_chord);
            se += ex * ex, emax = fmax(emax, ex), n++;
        }
        double rms = sqrt(se / (n ? n : 1));
        printf("jaw weight %.1f: lower teeth's motion vs the face's chin (%d vertices, largest move %.3f), beyond "
               "the arc-chord gap: rms %.4f (%.2f%%), max %.4f (%.2f%%)\n", weights[t], n, most, rms, 100 * rms / most, emax, 100 * emax / most);
        CHECK(n > 10);
        CHECK_MSG(rms < 0.01 * most && emax < 0.03 * most, "jaw follow rms %.4f max %.4f of %.4f", rms, emax, most);
        double du = 0;
        for (int k = 0; k < 16; k++) du = fmax(du, fabs(MU[k] - ui.matrix[k]));
        CHECK_MSG(du == 0.0, "upper teeth moved by %g", du);
    }
    memset(w, 0, sizeof(float) * (size_t)fl_face_weight_count(face));
    fl_face_set_weights(face, w);
    free(pos), free(nrm), free(w);
}

static void test_parts_off_draws_none(void)
{
    int i = find_part(pkg, "eye_left");
    if (i < 0) return;
    uint8_t *a = malloc((size_t)W * H * 4), *b = malloc((size_t)W * H * 4);
    fl_view view;
    render_eye(i, 5.0f, a, &view);
    fl_face_set_parts(face, 0);
    render_eye(i, 5.0f, b, &view);
    fl_face_set_parts(face, 1);
    size_t differ = 0;
    for (size_t k = 0; k < (size_t)W * H * 4; k += 4) differ += memcmp(a + k, b + k, 3) != 0;
    printf("parts off: %zu of %d pixels change in an eye close-up\n", differ, W * H);
    CHECK(differ > (size_t)(W * H / 50));
    free(a), free(b);
}

/* The shadow debug view (the skin's key-light visibility, grey) at quality 2. */
static void render_visibility(const fl_view *view, uint8_t *rgba)
{
    fl_render_options ro;
    fl_render_default_options(&ro);
    ro.quality = 2, ro.debug = FL_DEBUG_SHADOW;
    fl_face_set_render(face, &ro);
    fl_gl_context_bind_target(ctx);
    fl_gl_clear(0.0f, 0.0f, 0.0f);
    fl_face_draw(face, view);
    fl_gl_context_read_rgba(ctx, rgba);
}

static void test_parts_cast_shadows(void)
{
    int i = find_part(pkg, "eye_left");
    if (i < 0) return;
    fl_part *q = &pkg->parts[i];
    float keep[16];
    memcpy(keep, q->matrix, sizeof keep);
    double r = sqrt(q->matrix[0] * q->matrix[0] + q->matrix[1] * q->matrix[1] + q->matrix[2] * q->matrix[2]);
    /* the ball 4 r in front of its socket and 2.5 r up, lit from the upper left: its shadow
     * falls between the brows, clear of the ball's own picture */
    q->matrix[13] += (float)(2.5 * r), q->matrix[14] += (float)(4.0 * r);
    const double B[3] = {q->matrix[12], q->matrix[13], q->matrix[14]};
    fl_view view;
    fl_face_view_default(face, W, H, 0.0f, &view);
    double L[3] = {1.2, 0.6, 1.0}, ll = sqrt(L[0] * L[0] + L[1] * L[1] + L[2] * L[2]);
    for (int k = 0; k < 3; k++) L[k] /= ll, view.light[k] = (float)L[k];
    uint8_t *on = malloc((size_t)W * H * 4), *off = malloc((size_t)W * H * 4);
    render_visibility(&view, on);
    fl_face_set_parts(face, 0);
    render_visibility(&view, off);
    fl_face_set_parts(face, 1);
    memcpy(q->matrix, keep, sizeof keep);
    fl_render_options ro;
    fl_render_default_options(&ro);
    fl_face_set_render(face, &ro);
    /* each skin vertex facing the camera and the light, outside the ball's picture: in its
     * shadow when the ray toward the light passes within 0.8 r of B, clear of it past 1.3 r */
    fl_mesh_view m;
    fl_package_lod(pkg, 0, &m);
    float bc[4];
    for (int k = 0; k < 4; k++) bc[k] = view.mvp[k] * B[0] + view.mvp[4 + k] * B[1] + view.mvp[8 + k] * B[2] + view.mvp[12 + k];
    double bx = (bc[0] / bc[3] * 0.5 + 0.5) * W, by = (0.5 - bc[1] / bc[3] * 0.5) * H, br = fabs(view.mvp[0]) * r / bc[3] * 0.5 * W;
    int n_in = 0, dark_in = 0, n_out = 0, same_out = 0;
    for (uint32_t v = 0; v < m.vertex_count; v++) {
        const float *p = m.positions + 3 * v, *nv = m.normals + 3 * v;
        double d[3] = {B[0] - p[0], B[1] - p[1], B[2] - p[2]}, along = d[0] * L[0] + d[1] * L[1] + d[2] * L[2];
        double e[3] = {view.eye[0] - p[0], view.eye[1] - p[1], view.eye[2] - p[2]};
        double el = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
        if ((nv[0] * e[0] + nv[1] * e[1] + nv[2] * e[2]) < 0.5 * el || nv[0] * L[0] + nv[1] * L[1] + nv[2] * L[2] < 0.3) continue;
        double miss = sqrt(fmax(d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - along * along, 0.0));
        float c[4];
        for (int k = 0; k < 4; k++) c[k] = view.mvp[k] * p[0] + view.mvp[4 + k] * p[1] + view.mvp[8 + k] * p[2] + view.mvp[12 + k];
        int x = (int)((c[0] / c[3] * 0.5 + 0.5) * W), y = (int)((0.5 - c[1] / c[3] * 0.5) * H);
        if (x < 0 || y < 0 || x >= W || y >= H || hypot(x + 0.5 - bx, y + 0.5 - by) < br + 3) continue;
        int a = on[4 * ((size_t)y * W + x)], b = off[4 * ((size_t)y * W + x)];
        if (b < 200) continue;   /* the skin shadows this vertex itself (or it is hidden) */
        if (along > 0 && miss < 0.8 * r) n_in++, dark_in += a < 0.5 * b;
        else if (along < 0 || miss > 1.3 * r) n_out++, same_out += abs(a - b) <= 8;
    }
    printf("part shadows: %d of %d skin vertices in the moved eyeball's analytic shadow are darker than half their "
           "parts-off visibility; %d of %d clear of it keep theirs (within 8/255)\n", dark_in, n_in, same_out, n_out);
    CHECK_MSG(n_in >= 20 && dark_in >= 0.9 * n_in, "in the shadow: %d of %d dark", dark_in, n_in);
    CHECK_MSG(n_out >= 200 && same_out >= 0.98 * n_out, "clear of it: %d of %d unchanged", same_out, n_out);
    free(on), free(off);
}

int main(void)
{
    pkg = fl_test_load_package("demo.facepkg");
    if (!pkg) return FL_TEST_REPORT();
    fl_status st = fl_gl_context_create(FL_GL_OSMESA, W, H, &ctx);
    CHECK_STATUS(st, FL_OK);
    if (!st) st = fl_face_create(pkg, NULL, &face);
    CHECK_STATUS(st, FL_OK);
    if (!st) {
        CHECK(fl_package_part_count(pkg) >= 9);
        RUN(test_gaze_turns_the_iris_centre);
        RUN(test_rendered_pupil_follows_the_gaze);
        RUN(test_lids_follow_the_gaze);
        RUN(test_lower_teeth_follow_the_jaw_map);
        RUN(test_parts_off_draws_none);
        RUN(test_parts_cast_shadows);
    }
    fl_face_destroy(face);
    fl_gl_context_destroy(ctx);
    fl_package_free(pkg);
    return FL_TEST_REPORT();
}
