/* test_lod_truth.c: the coarsest level of detail, displaced by the runtime's CPU displacement
 * (fl_displace_cpu, the reference of the GL pass), against its truth: level 0 displaced the
 * same way, read at the level-0 surface point each coarse vertex stands for (the nearest
 * point of a level-0 triangle facing the same way, so a vertex on the upper lip never takes
 * the lower lip's motion across the slit). Every map at weight 1; errors relative to the
 * map's largest level-0 displacement. Bounds: level 0's (CONTRACTS.md: a coarser level's
 * vertices are level-0 vertices): no map's rel RMS above 1% or rel max above 25%, the median
 * map's rel max ≤ 5% (issue 10). */
#include "facelib.h"
#include "fl_test.h"

/* The displaced positions of one level under one map at weight 1. */
static float *displaced(const fl_package *pkg, const fl_mesh_view *m, int map)
{
    int w, h;
    fl_package_map_size(pkg, &w, &h);
    size_t n = m->vertex_count;
    float *pos = calloc(3 * n, sizeof(float)), *nrm = calloc(3 * n, sizeof(float));
    fl_displace_rings rings = {0};
    CHECK(pos && nrm);
    if (pos && nrm) {
        CHECK_STATUS(fl_displace_rings_build(m, &rings), FL_OK);
        fl_displace_cpu(m, &rings, w, h, fl_package_map_pixels(pkg, map), pos, nrm);
    }
    fl_displace_rings_free(&rings);
    free(nrm);
    return pos;
}

static void sub3(const float *a, const float *b, double *o) { for (int k = 0; k < 3; k++) o[k] = (double)a[k] - b[k]; }
static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* Barycentric weights of the point of triangle (a, b, c) nearest to p (Ericson's regions). */
static void closest_bary(const float *p, const float *a, const float *b, const float *c, double *l)
{
    double ab[3], ac[3], ap[3], bp[3], cp[3];
    sub3(b, a, ab); sub3(c, a, ac); sub3(p, a, ap); sub3(p, b, bp); sub3(p, c, cp);
    double d1 = dot3(ab, ap), d2 = dot3(ac, ap), d3 = dot3(ab, bp), d4 = dot3(ac, bp), d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    double va = d3 * d6 - d5 * d4, vb = d5 * d2 - d1 * d6, vc = d1 * d4 - d3 * d2;
    if (d1 <= 0 && d2 <= 0) { l[0] = 1; l[1] = l[2] = 0; return; }
    if (d3 >= 0 && d4 <= d3) { l[1] = 1; l[0] = l[2] = 0; return; }
    if (d6 >= 0 && d5 <= d6) { l[2] = 1; l[0] = l[1] = 0; return; }
    if (vc <= 0 && d1 >= 0 && d3 <= 0) { double t = d1 / (d1 - d3); l[0] = 1 - t; l[1] = t; l[2] = 0; return; }
    if (vb <= 0 && d2 >= 0 && d6 <= 0) { double t = d2 / (d2 - d6); l[0] = 1 - t; l[2] = t; l[1] = 0; return; }
    if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) {
        double t = (d4 - d3) / ((d4 - d3) + (d5 - d6)); l[1] = 1 - t; l[2] = t; l[0] = 0; return;
    }
    double den = 1.0 / (va + vb + vc);
    l[1] = vb * den; l[2] = vc * den; l[0] = 1 - l[1] - l[2];
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void test_coarsest_level_against_truth(void)
{
    fl_package *pkg = fl_test_load_package("demo.facepkg");
    if (!pkg) return;
    int lods = fl_package_lod_count(pkg), maps = fl_package_map_count(pkg);
    CHECK_MSG(lods >= 3, "demo.facepkg has %d levels (baked with --lods 3)", lods);
    fl_mesh_view m0, mc;
    if (lods < 2 || fl_package_lod(pkg, 0, &m0) || fl_package_lod(pkg, lods - 1, &mc)) {
        fl_package_free(pkg);
        return;
    }
    /* each coarse deforming vertex: its level-0 triangle and weights (once, for all maps) */
    uint32_t nc = mc.vertex_count, nf = m0.index_count / 3;
    uint32_t *face = calloc(nc, sizeof *face);
    double *bary = calloc(3 * (size_t)nc, sizeof *bary);
    CHECK(face && bary);
    for (uint32_t v = 0; face && bary && v < nc; v++) {
        double best = HUGE_VAL;
        face[v] = UINT32_MAX;
        if (mc.deform[v] < 0.5f) continue;
        const float *p = mc.positions + 3 * v, *n = mc.normals + 3 * v;
        for (uint32_t f = 0; f < nf; f++) {
            const uint32_t *t = m0.indices + 3 * f;
            if (m0.deform[t[0]] < 0.5f || m0.deform[t[1]] < 0.5f || m0.deform[t[2]] < 0.5f) continue;
            const float *a = m0.positions + 3 * t[0], *b = m0.positions + 3 * t[1], *c = m0.positions + 3 * t[2];
            double ab[3], ac[3];
            sub3(b, a, ab); sub3(c, a, ac);
            double fn[3] = {ab[1] * ac[2] - ab[2] * ac[1], ab[2] * ac[0] - ab[0] * ac[2], ab[0] * ac[1] - ab[1] * ac[0]};
            double len = sqrt(dot3(fn, fn));
            if (len <= 0 || (fn[0] * n[0] + fn[1] * n[1] + fn[2] * n[2]) < 0.5 * len) continue;   /* faces the other way */
            double l[3], q[3];
            closest_bary(p, a, b, c, l);
            for (int k = 0; k < 3; k++) q[k] = l[0] * a[k] + l[1] * b[k] + l[2] * c[k] - p[k];
            double d = dot3(q, q);
            if (d < best) { best = d; face[v] = f; memcpy(bary + 3 * v, l, sizeof l); }
        }
    }
    double *rel_max = calloc((size_t)maps, sizeof *rel_max);
    int measured = 0;
    for (int i = 0; face && bary && rel_max && i < maps; i++) {
        float *p0 = displaced(pkg, &m0, i), *pc = displaced(pkg, &mc, i);
        if (!p0 || !pc) { free(p0); free(pc); break; }
        double peak = 0, sum2 = 0, mx = 0;
        int moving = 0;
        for (uint32_t v = 0; v < m0.vertex_count; v++) {
            double d[3];
            sub3(p0 + 3 * v, m0.positions + 3 * v, d);
            peak = fmax(peak, sqrt(dot3(d, d)));
        }
        for (uint32_t v = 0; v < nc && peak > 0; v++) {
            if (face[v] == UINT32_MAX) continue;
            const uint32_t *t = m0.indices + 3 * face[v];
            double truth[3] = {0, 0, 0}, got[3], e[3];
            for (int j = 0; j < 3; j++) {
                double d[3];
                sub3(p0 + 3 * t[j], m0.positions + 3 * t[j], d);
                for (int k = 0; k < 3; k++) truth[k] += bary[3 * v + j] * d[k];
            }
            if (sqrt(dot3(truth, truth)) <= 1e-4 * peak) continue;   /* the vertices the map moves */
            sub3(pc + 3 * v, mc.positions + 3 * v, got);
            for (int k = 0; k < 3; k++) e[k] = got[k] - truth[k];
            double err = sqrt(dot3(e, e));
            sum2 += err * err;
            mx = fmax(mx, err);
            moving++;
        }
        free(p0);
        free(pc);
        if (!moving) continue;
        fl_map_info info;
        fl_package_map_info(pkg, i, &info);
        double rms = sqrt(sum2 / moving) / peak;
        rel_max[measured++] = mx / peak;
        printf("  level %d, %s: %d vertices, rel RMS %.4f, rel max %.4f\n", lods - 1, info.name, moving, rms, mx / peak);
        CHECK_MSG(rms <= 0.01 && mx <= 0.25 * peak, "%s: level %d rel RMS %.4f, rel max %.4f", info.name, lods - 1,
                  rms, mx / peak);
    }
    CHECK(measured == maps);
    if (measured) {
        qsort(rel_max, (size_t)measured, sizeof *rel_max, cmp_double);
        double median = measured % 2 ? rel_max[measured / 2] : 0.5 * (rel_max[measured / 2 - 1] + rel_max[measured / 2]);
        printf("  level %d: median rel max %.4f, worst %.4f over %d maps\n", lods - 1, median, rel_max[measured - 1], measured);
        CHECK_MSG(median <= 0.05, "median rel max %.4f", median);
    }
    free(rel_max);
    free(face);
    free(bary);
    fl_package_free(pkg);
}

int main(void)
{
    RUN(test_coarsest_level_against_truth);
    return FL_TEST_REPORT();
}
