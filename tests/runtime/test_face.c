/* test_face.c: the face object on real packages (the default face, ICT-FaceKit), under
 * OSMesa and EGL: displaced vertices from the GL pass (transform feedback) and from the CPU
 * path equal the baker's reconstruction of the same expression — Σ a_i·bilinear(A_i·RGB_i)
 * at each vertex's deformation UV, back to model space through T, B = w·(N × T), N of the
 * displacement frame (_DNORMAL/_DTANGENT where the package has them) —
 * recomputed here in double from the package's own data; plus names, keys, LODs, the
 * simulation settling inside the face, pixel release and stats. */
#include "facelib.h"
#include "fl_test.h"

/* The baker's measurement (docs/DESIGN.md §3.7), independently of fl_displace.c. */
static double bilinear_premul(const float *px, int w, int h, double u, double v, int c)
{
    double x = u * w - 0.5, y = (1.0 - v) * h - 0.5;
    int x0 = (int)floor(x), y0 = (int)floor(y);
    double tx = x - x0, ty = y - y0, s = 0;
    for (int j = 0; j < 2; j++)
        for (int i = 0; i < 2; i++) {
            int xi = x0 + i < 0 ? 0 : x0 + i >= w ? w - 1 : x0 + i;
            int yj = y0 + j < 0 ? 0 : y0 + j >= h ? h - 1 : y0 + j;
            const float *t = px + 4 * ((size_t)yj * w + xi);
            s += (i ? tx : 1 - tx) * (j ? ty : 1 - ty) * ((double)t[3] * t[c]);
        }
    return s;
}

static void reconstruct(const fl_package *pkg, const fl_mesh_view *m, const float *weights, double *out)
{
    int w, h, n = fl_package_map_count(pkg);
    fl_package_map_size(pkg, &w, &h);
    for (uint32_t v = 0; v < m->vertex_count; v++) {
        const float *P = m->positions + 3 * v, *N = m->disp_normals + 3 * v, *T = m->disp_tangents + 4 * v;
        double d[3] = {0, 0, 0};
        if (m->deform[v] > 0.5f)
            for (int i = 0; i < n; i++)
                if (weights[i] != 0.0f)
                    for (int c = 0; c < 3; c++)
                        d[c] += weights[i] * bilinear_premul(fl_package_map_pixels(pkg, i), w, h, m->deform_uv[2 * v],
                                                             m->deform_uv[2 * v + 1], c);
        double B[3] = {T[3] * ((double)N[1] * T[2] - (double)N[2] * T[1]), T[3] * ((double)N[2] * T[0] - (double)N[0] * T[2]),
                       T[3] * ((double)N[0] * T[1] - (double)N[1] * T[0])};
        for (int c = 0; c < 3; c++) out[3 * v + c] = P[c] + T[c] * d[0] + B[c] * d[1] + N[c] * d[2];
    }
}


/* A smile and an open jaw, by whatever names the package has (ARKit or _L/_R). */
static const char *SPEC = "jawOpen=0.8,mouthSmileLeft=0.6,mouthSmile_R=0.6,eyeBlinkLeft=0.5";

/* Where the normal should go: N turned by the rotation that takes the area-weighted normal of
 * the vertex's triangles on the neutral to that on the reconstructed (displaced) mesh. The
 * same estimate on both meshes, so the package's seams and split vertices cancel out; copies
 * of one point whose normals agree (a UV seam, not a fold) pool their triangles: both
 * copies lie on one surface and must shade alike. */
static const float *g_pos;
static int cmp_pos(const void *a, const void *b)
{
    const float *p = g_pos + 3 * *(const uint32_t *)a, *q = g_pos + 3 * *(const uint32_t *)b;
    for (int c = 0; c < 3; c++)
        if (p[c] != q[c]) return p[c] < q[c] ? -1 : 1;
    return 0;
}
static void expected_normals(const fl_mesh_view *m, const double *ref, int pool_copies, double *out)
{
    size_t nv = m->vertex_count;
    double *a0 = calloc(nv * 3, sizeof(double)), *a1 = calloc(nv * 3, sizeof(double));
    uint32_t *ord = malloc(nv * sizeof *ord), *rep = malloc(nv * sizeof *rep);
    for (uint32_t v = 0; v < nv; v++) ord[v] = v;
    g_pos = m->positions;
    qsort(ord, nv, sizeof *ord, cmp_pos);
    for (size_t i = 0, j; i < nv; i = j) {
        for (j = i + 1; j < nv && cmp_pos(ord + i, ord + j) == 0; j++) {}
        for (size_t k = i; k < j; k++) {
            const float *n = m->normals + 3 * ord[k];
            rep[ord[k]] = ord[k];
            for (size_t q = i; q < k; q++) {
                const float *o = m->normals + 3 * ord[q];
                if (pool_copies && n[0] * o[0] + n[1] * o[1] + n[2] * o[2] > 0.9f) { rep[ord[k]] = rep[ord[q]]; break; }
            }
        }
    }
    for (uint32_t t = 0; t + 2 < m->index_count; t += 3) {
        const uint32_t *f = m->indices + t;
        double c0[3], c1[3], e[4][3];
        for (int c = 0; c < 3; c++) {
            e[0][c] = (double)m->positions[3 * f[1] + c] - m->positions[3 * f[0] + c];
            e[1][c] = (double)m->positions[3 * f[2] + c] - m->positions[3 * f[0] + c];
            e[2][c] = ref[3 * f[1] + c] - ref[3 * f[0] + c];
            e[3][c] = ref[3 * f[2] + c] - ref[3 * f[0] + c];
        }
        for (int c = 0; c < 3; c++) {
            int i = (c + 1) % 3, j = (c + 2) % 3;
            c0[c] = e[0][i] * e[1][j] - e[0][j] * e[1][i];
            c1[c] = e[2][i] * e[3][j] - e[2][j] * e[3][i];
        }
        for (int k = 0; k < 3; k++)
            for (int c = 0; c < 3; c++) a0[3 * rep[f[k]] + c] += c0[c], a1[3 * rep[f[k]] + c] += c1[c];
    }
    for (size_t v = 0; v < nv; v++)
        if (rep[v] != v) memcpy(a0 + 3 * v, a0 + 3 * rep[v], 3 * sizeof(double)), memcpy(a1 + 3 * v, a1 + 3 * rep[v], 3 * sizeof(double));
    free(ord), free(rep);
    for (size_t v = 0; v < nv; v++) {
        double *n0 = a0 + 3 * v, *n1 = a1 + 3 * v, N[3], l0 = 0, l1 = 0;
        for (int c = 0; c < 3; c++) N[c] = m->normals[3 * v + c], l0 += n0[c] * n0[c], l1 += n1[c] * n1[c];
        if (!(l0 > 0) || !(l1 > 0)) { memcpy(out + 3 * v, N, sizeof N); continue; }
        for (int c = 0; c < 3; c++) n0[c] /= sqrt(l0), n1[c] /= sqrt(l1);
        double x[3] = {n0[1] * n1[2] - n0[2] * n1[1], n0[2] * n1[0] - n0[0] * n1[2], n0[0] * n1[1] - n0[1] * n1[0]};
        double cs = n0[0] * n1[0] + n0[1] * n1[1] + n0[2] * n1[2], xn = x[0] * N[0] + x[1] * N[1] + x[2] * N[2];
        double xN[3] = {x[1] * N[2] - x[2] * N[1], x[2] * N[0] - x[0] * N[2], x[0] * N[1] - x[1] * N[0]}, l = 0;
        for (int c = 0; c < 3; c++) out[3 * v + c] = N[c] * cs + xN[c] + x[c] * (cs > -0.999 ? xn / (1 + cs) : 0), l += out[3 * v + c] * out[3 * v + c];
        for (int c = 0; c < 3; c++) out[3 * v + c] /= sqrt(l);
    }
    free(a0), free(a1);
}

static void check_displaced(const char *name)
{
    fl_package *pkg = fl_test_load_package(name);
    if (!pkg) return;
    fl_mesh_view m;
    CHECK_STATUS(fl_package_lod(pkg, 0, &m), FL_OK);
    size_t nv = m.vertex_count;
    double *ref = malloc(nv * 3 * sizeof(double));
    float *pc = malloc(nv * 12), *nc = malloc(nv * 12), *pg = malloc(nv * 12), *ng = malloc(nv * 12);
    fl_face_options cpu = {0}, gl = {0};
    cpu.cpu = 1, cpu.keep_pixels = 1;   /* the CPU path keeps a sparse copy and frees the package's pixels otherwise */
    gl.keep_pixels = 1;   /* the reference below reads the maps */
    fl_face *fc = NULL, *fg = NULL;
    CHECK_STATUS(fl_face_create(pkg, &cpu, &fc), FL_OK);
    CHECK_STATUS(fl_face_create(pkg, &gl, &fg), FL_OK);
    if (!fc || !fg) goto out;
    int n = fl_face_weight_count(fg);
    float *wts = calloc((size_t)n, sizeof(float));
    CHECK_STATUS(fl_face_parse_weights(fg, SPEC, wts), FL_OK);
    double wsum = 0;
    for (int i = 0; i < n; i++) wsum += fabs(wts[i]);
    CHECK(wsum > 1.0);   /* the names resolved to maps */
    reconstruct(pkg, &m, wts, ref);
    CHECK_STATUS(fl_face_set_weights(fc, wts), FL_OK);
    CHECK_STATUS(fl_face_set_weights(fg, wts), FL_OK);
    CHECK_STATUS(fl_face_update(fc, 0), FL_OK);
    CHECK_STATUS(fl_face_update(fg, 0), FL_OK);
    CHECK_STATUS(fl_face_displaced(fc, pc, nc), FL_OK);
    CHECK_STATUS(fl_face_displaced(fg, pg, ng), FL_OK);
    double maxd = 0, ec = 0, eg = 0, en = 0, moved = 0;
    for (size_t v = 0; v < nv; v++) {
        double dd = 0;
        for (int c = 0; c < 3; c++) {
            double d = ref[3 * v + c] - m.positions[3 * v + c];
            dd += d * d;
            ec = fmax(ec, fabs(pc[3 * v + c] - ref[3 * v + c]));
            eg = fmax(eg, fabs(pg[3 * v + c] - ref[3 * v + c]));
            en = fmax(en, fabs(nc[3 * v + c] - ng[3 * v + c]));
        }
        maxd = fmax(maxd, sqrt(dd));
        moved += sqrt(dd) > 1e-3;
    }
    double extent = 0;
    for (int c = 0; c < 3; c++) extent = fmax(extent, fabs(m.positions[c]));
    /* float precision: relative to the largest displacement, and in ulps of the coordinates */
    printf("  %s: %zu vertices (%.0f moved, max |d| %.4g): CPU path vs baker %.3g, GL vs baker %.3g "
           "(rel %.2g / %.2g), normals CPU vs GL %.3g\n", name, nv, moved, maxd, ec, eg, ec / maxd, eg / maxd, en);
    /* The normals follow the displaced surface (not only CPU == GL), at every vertex. Also
     * printed: the same against each copy's own half ring at UV seams (the estimate before
     * copies were pooled), which differs where the two sides of a seam are displaced
     * differently (a crease in the displaced mesh). */
    double *want = malloc(nv * 3 * sizeof(double)), rms[2] = {0, 0}, worst[2] = {0, 0};
    size_t off10[2] = {0, 0}, counted = 0, worst_v = 0;
    for (int pass = 0; pass < 2; pass++) {
        double se = 0;
        counted = 0;
        expected_normals(&m, ref, pass == 0, want);
        for (size_t v = 0; v < nv; v++) {
            double dd = 0, dot = 0;
            for (int c = 0; c < 3; c++) dd += pow(ref[3 * v + c] - m.positions[3 * v + c], 2), dot += want[3 * v + c] * ng[3 * v + c];
            if (!(m.deform[v] > 0.5f) || sqrt(dd) <= 1e-3) continue;
            double ang = acos(fmax(-1.0, fmin(1.0, dot))) * 57.29577951308232;   /* degrees */
            if (ang > worst[pass]) worst[pass] = ang, worst_v = pass == 0 ? v : worst_v;
            se += ang * ang, counted++, off10[pass] += ang > 10.0;
        }
        rms[pass] = sqrt(se / (double)counted);
    }
    printf("  %s: displaced normals vs the displaced surface's: rms %.2f deg, max %.2f deg (vertex %zu), %zu of %zu over 10 deg\n"
           "  %s: (vs each seam copy's own half ring: rms %.2f deg, max %.1f deg, %zu over 10 deg)\n",
           name, rms[0], worst[0], worst_v, off10[0], counted, name, rms[1], worst[1], off10[1]);
    CHECK(rms[0] <= 0.2);
    CHECK(worst[0] <= 2.0);     /* every vertex, the slits included */
    CHECK(off10[0] == 0);
    free(want);
    CHECK(moved > 10);
    CHECK(ec <= 2e-6 * maxd + 1e-6);
    CHECK(eg <= 2e-6 * maxd + 1e-6);
    CHECK(en <= 1e-3);
    free(wts);
out:
    fl_face_destroy(fc);
    fl_face_destroy(fg);
    free(ref), free(pc), free(nc), free(pg), free(ng);
    fl_package_free(pkg);
}

static void test_displaced_demo(void) { check_displaced("demo.facepkg"); }
static void test_displaced_ict(void) { check_displaced("ict.facepkg"); }

/* Names, keys, LODs, simulation, release of pixels, stats — on the default face. */
static void test_face_object(void)
{
    fl_package *pkg = fl_test_load_package("demo.facepkg");
    if (!pkg) return;
    size_t before = fl_package_cpu_bytes(pkg);
    fl_face_options opt = {0};
    opt.interp = FL_INTERP_LINEAR;
    opt.simulate = 0;
    fl_face *f = NULL;
    CHECK_STATUS(fl_face_create(pkg, &opt, &f), FL_OK);
    if (!f) { fl_package_free(pkg); return; }
    CHECK(fl_package_map_pixels(pkg, 0) == NULL);           /* uploaded, then freed */
    CHECK(fl_package_cpu_bytes(pkg) < before);
    int n = fl_face_weight_count(f), w, h;
    fl_package_map_size(pkg, &w, &h);
    float *a = calloc((size_t)n, 4), *b = calloc((size_t)n, 4), *zero = calloc((size_t)n, 4);
    float *m1 = malloc((size_t)w * h * 16), *m2 = malloc((size_t)w * h * 16);
    /* eyeBlinkLeft (ARKit) and eyeBlink_L name the same map */
    CHECK_STATUS(fl_face_parse_weights(f, "eyeBlinkLeft=0.7", a), FL_OK);
    CHECK_STATUS(fl_face_parse_weights(f, "eyeBlink_L=0.7", b), FL_OK);
    CHECK(memcmp(a, b, (size_t)n * 4) == 0);
    CHECK_STATUS(fl_face_parse_weights(f, "noSuchShape=1", a), FL_E_NAME);
    CHECK_STATUS(fl_face_parse_weights(f, "jawOpen=abc", a), FL_E_ARGUMENT);
    CHECK_STATUS(fl_face_set_weight(f, "noSuchShape", 1), FL_E_NAME);
    /* keys: halfway between neutral and jawOpen (linear) = 0.5·jawOpen composed directly */
    CHECK_STATUS(fl_face_parse_weights(f, "jawOpen=1", a), FL_OK);
    CHECK_STATUS(fl_face_key(f, 0.0f, zero), FL_OK);
    CHECK_STATUS(fl_face_key(f, 1.0f, a), FL_OK);
    CHECK_STATUS(fl_face_key(f, 0.5f, a), FL_E_ARGUMENT);   /* times must increase */
    CHECK_STATUS(fl_face_update(f, 0.5f), FL_OK);
    CHECK_STATUS(fl_face_read_map(f, m1), FL_OK);
    CHECK_STATUS(fl_face_parse_weights(f, "jawOpen=0.5", b), FL_OK);
    CHECK_STATUS(fl_face_set_weights(f, b), FL_OK);
    CHECK_STATUS(fl_face_update(f, 0.0f), FL_OK);
    CHECK_STATUS(fl_face_read_map(f, m2), FL_OK);
    double e = 0, mx = 0;
    for (size_t i = 0; i < (size_t)w * h * 4; i++)
        if (i % 4 != 3) e = fmax(e, fabs(m1[i] - m2[i])), mx = fmax(mx, fabs(m2[i]));
    CHECK(mx > 0.1);
    CHECK(e <= 1e-6 * mx);
    /* LODs share the maps */
    int lods = fl_package_lod_count(pkg);
    CHECK_STATUS(fl_face_set_lod(f, lods), FL_E_ARGUMENT);
    if (lods > 1) {
        fl_mesh_view lv;
        fl_package_lod(pkg, lods - 1, &lv);
        float *p = malloc((size_t)lv.vertex_count * 12), *q = malloc((size_t)lv.vertex_count * 12);
        CHECK_STATUS(fl_face_set_lod(f, lods - 1), FL_OK);
        CHECK_STATUS(fl_face_displaced(f, p, q), FL_OK);
        free(p), free(q);
        CHECK_STATUS(fl_face_set_lod(f, 0), FL_OK);
    } else {
        printf("  (package has one LOD)\n");
    }
    fl_stats st;
    fl_face_stats(f, &st);
    CHECK(st.stage[FL_STAGE_COMPOSE].count >= 3 && st.stage[FL_STAGE_INTERP].count >= 1);
    CHECK(st.stage[FL_STAGE_COMPOSE].gpu_avg_ms > 0 && st.stage[FL_STAGE_COMPOSE].cpu_max_ms >= st.stage[FL_STAGE_COMPOSE].cpu_min_ms);
    CHECK(st.gpu_bytes > (size_t)w * h * 16 * 4 && st.textures >= 6 && st.buffers >= 2);
    printf("  stats: compose %ld runs, gpu %.3f ms avg; %zu GPU bytes in %d textures + %d buffers, %zu CPU bytes\n",
           st.stage[FL_STAGE_COMPOSE].count, st.stage[FL_STAGE_COMPOSE].gpu_avg_ms, st.gpu_bytes, st.textures,
           st.buffers, st.cpu_bytes);
    fl_face_destroy(f);
    free(a), free(b), free(zero), free(m1), free(m2);
    fl_package_free(pkg);
}

/* The simulation inside the face (GL and CPU path agree) and settles to the held E. */
static void test_face_sim(void)
{
    fl_package *pkg = fl_test_load_package("demo.facepkg");
    if (!pkg) return;
    int w, h;
    fl_package_map_size(pkg, &w, &h);
    size_t nf = (size_t)w * h * 4;
    float *mg = malloc(nf * 4), *mc = malloc(nf * 4), *E = malloc(nf * 4);
    fl_face *fg = NULL, *fc = NULL;
    fl_face_options og = {0}, oc = {0};
    og.simulate = oc.simulate = 1, og.keep_pixels = oc.keep_pixels = 1, oc.cpu = 1;
    CHECK_STATUS(fl_face_create(pkg, &og, &fg), FL_OK);
    CHECK_STATUS(fl_face_create(pkg, &oc, &fc), FL_OK);
    if (fg && fc) {
        int n = fl_face_weight_count(fg);
        float *zero = calloc((size_t)n, 4), *wt = calloc((size_t)n, 4);
        CHECK_STATUS(fl_face_parse_weights(fg, "jawOpen=1", wt), FL_OK);
        fl_face *faces[2] = {fg, fc};
        for (int k = 0; k < 2; k++) {
            fl_face_set_weights(faces[k], zero);
            fl_face_update(faces[k], 0.0f);
            fl_face_set_weights(faces[k], wt);
            for (int s = 0; s < 3; s++) CHECK_STATUS(fl_face_update(faces[k], 1.0f / 60), FL_OK);
        }
        CHECK_STATUS(fl_face_read_map(fg, mg), FL_OK);
        CHECK_STATUS(fl_face_read_map(fc, mc), FL_OK);
        double e = 0, mx = 0;
        for (size_t i = 0; i < nf; i++) e = fmax(e, fabs(mg[i] - mc[i])), mx = fmax(mx, fabs(mc[i]));
        printf("  face sim after 3 frames: GL vs CPU rel err %.3g\n", e / mx);
        CHECK(e <= 1e-3 * mx);
        /* hold it: D → E. A small step, so that the half-texel clamp does not rate-limit it. */
        /* (on the CPU path: the same code as GL, just checked above, and faster on llvmpipe) */
        CHECK_STATUS(fl_face_reset_sim(fc), FL_OK);   /* at rest on jawOpen = 1 */
        CHECK_STATUS(fl_face_update(fc, 0.0f), FL_OK);
        for (int i = 0; i < n; i++) wt[i] *= 0.98f;
        fl_face_set_weights(fc, wt);
        for (int s = 0; s < 150; s++) fl_face_update(fc, 1.0f / 60);
        CHECK_STATUS(fl_face_read_map(fc, mg), FL_OK);
        fl_face_options o2 = {0};
        o2.keep_pixels = 1;
        fl_face *fe = NULL;
        CHECK_STATUS(fl_face_create(pkg, &o2, &fe), FL_OK);
        fl_face_set_weights(fe, wt);
        fl_face_read_map(fe, E);
        double d = 0;
        for (size_t i = 0; i < nf; i++) d = fmax(d, fabs(mg[i] - E[i]));
        printf("  face sim, 2%% step held 2.5 s: max |D - E| = %.3g (max |E| %.3g)\n", d, mx);
        CHECK(d <= 1e-5 * mx);
        fl_face_destroy(fe);
        free(zero), free(wt);
    }
    fl_face_destroy(fg);
    fl_face_destroy(fc);
    free(mg), free(mc), free(E);
    fl_package_free(pkg);
}

/* A step of expression: jawOpen 0 → 1 at rest, at 60 fps, on the CPU path and in GL. The skin
 * must reach max |D − E| < 1% of max |E| within STEP_FRAMES frames (facelib.h's statement). */
enum { STEP_FRAMES = 12 };
static void test_face_step(void)
{
    fl_package *pkg = fl_test_load_package("demo.facepkg");
    if (!pkg) return;
    int w, h;
    fl_package_map_size(pkg, &w, &h);
    size_t nf = (size_t)w * h * 4;
    float *D = malloc(nf * 4), *E = malloc(nf * 4), *Dc = malloc(nf * 4);
    for (int cpu = 1; cpu >= 0; cpu--) {
        fl_face_options o = {0};
        o.simulate = 1, o.keep_pixels = 1, o.cpu = cpu;
        fl_face *f = NULL;
        CHECK_STATUS(fl_face_create(pkg, &o, &f), FL_OK);
        if (!f) continue;
        int n = fl_face_weight_count(f);
        float *zero = calloc((size_t)n, 4), *wt = calloc((size_t)n, 4);
        CHECK_STATUS(fl_face_parse_weights(f, "jawOpen=1", wt), FL_OK);
        fl_face_set_weights(f, zero);
        CHECK_STATUS(fl_face_update(f, 0.0f), FL_OK);   /* at rest on the neutral */
        fl_face_set_weights(f, wt);
        int settled = -1;
        double mx = 0, dev = 0, peak = 0;
        char trace[512] = "";
        for (int fr = 1; fr <= STEP_FRAMES && settled < 0; fr++) {
            CHECK_STATUS(fl_face_update(f, 1.0f / 60), FL_OK);
            CHECK_STATUS(fl_face_read_map(f, D), FL_OK);
            if (fr == 1) {   /* E itself: the same face with the simulation off */
                fl_face_options oe = {0};
                oe.keep_pixels = 1, oe.cpu = 1;
                fl_face *fe = NULL;
                CHECK_STATUS(fl_face_create(pkg, &oe, &fe), FL_OK);
                if (fe) fl_face_set_weights(fe, wt), fl_face_read_map(fe, E);
                fl_face_destroy(fe);
                for (size_t i = 0; i < nf; i++)
                    if (i % 4 != 3) mx = fmax(mx, fabs(E[i]));
            }
            dev = 0;
            for (size_t i = 0; i < nf; i++)
                if (i % 4 != 3) dev = fmax(dev, fabs((double)D[i] - E[i]));
            CHECK_MSG(dev == dev, "NaN in the simulated map");
            peak = fmax(peak, dev);
            if (fr == 2 && cpu) memcpy(Dc, D, nf * 4);
            if (fr == 2 && !cpu) {   /* finely cut frames (the clamp's sub-steps): GL == CPU */
                double e = 0;
                for (size_t i = 0; i < nf; i++) e = fmax(e, fabs((double)D[i] - Dc[i]));
                printf("  GL vs CPU after 2 frames of the step: rel err %.3g\n", e / mx);
                CHECK(e <= 1e-4 * mx);
            }
            size_t len = strlen(trace);
            snprintf(trace + len, sizeof trace - len, " %.3f", dev / mx);
            if (dev < 0.01 * mx) settled = fr;
        }
        printf("  %s: jawOpen 0->1 at 60 fps, max|D-E|/max|E| per frame:%s; below 1%% at frame %d (bound %d), max|E| %.3g\n",
               cpu ? "CPU" : "GL", trace, settled, STEP_FRAMES, mx);
        CHECK_MSG(settled > 0, "%s: max|D-E| %.3g of max|E| after %d frames", cpu ? "CPU" : "GL", dev / mx, STEP_FRAMES);
        CHECK(peak <= 1.0001 * mx);   /* no overshoot beyond the step itself */
        free(zero), free(wt);
        fl_face_destroy(f);
    }
    free(D), free(E), free(Dc);
    fl_package_free(pkg);
}

/* RGBA16F targets (opt.half): the same expression map as the float CPU path within half precision. */
static void test_half_targets(void)
{
    fl_package *pkg = fl_test_load_package("demo.facepkg");
    if (!pkg) return;
    int w, h;
    fl_package_map_size(pkg, &w, &h);
    size_t nf = (size_t)w * h * 4;
    float *a = malloc(nf * 4), *b = malloc(nf * 4);
    fl_face_options oh = {0}, oc = {0};
    oh.half = 1, oh.keep_pixels = 1, oc.cpu = 1;
    fl_face *fh = NULL, *fc = NULL;
    CHECK_STATUS(fl_face_create(pkg, &oh, &fh), FL_OK);
    CHECK_STATUS(fl_face_create(pkg, &oc, &fc), FL_OK);
    if (fh && fc) {
        float *wt = calloc((size_t)fl_face_weight_count(fh), 4);
        CHECK_STATUS(fl_face_parse_weights(fh, SPEC, wt), FL_OK);
        fl_face_set_weights(fh, wt), fl_face_set_weights(fc, wt);
        CHECK_STATUS(fl_face_read_map(fh, a), FL_OK);
        CHECK_STATUS(fl_face_read_map(fc, b), FL_OK);
        double e = 0, mx = 0;
        for (size_t i = 0; i < nf; i++) e = fmax(e, fabs(a[i] - b[i])), mx = fmax(mx, fabs(b[i]));
        printf("  RGBA16F expression map vs float CPU reference: rel err %.3g (one half-float store: <= 2^-10 relative when the driver truncates)\n", e / mx);
        CHECK(e <= 2e-3 * mx);
        free(wt);
    }
    fl_face_destroy(fh), fl_face_destroy(fc);
    free(a), free(b);
    fl_package_free(pkg);
}

int main(void)
{
    const int backends[2] = {FL_GL_OSMESA, FL_GL_EGL};
    for (int b = 0; b < 2; b++) {
        fl_gl_context *ctx = NULL;
        fl_status st = fl_gl_context_create(backends[b], 32, 32, &ctx);
        CHECK_STATUS(st, FL_OK);
        if (st) continue;
        printf("# %s\n", fl_gl_context_description(ctx));
        RUN(test_displaced_demo);
        RUN(test_displaced_ict);
        if (b == 0) {   /* the face logic once; the GL passes run under both backends above */
            RUN(test_face_object);
            RUN(test_face_sim);
            RUN(test_face_step);
            RUN(test_half_targets);
        }
        fl_gl_context_destroy(ctx);
    }
    /* No context current: a clear error, not a crash. */
    fl_package *pkg = fl_test_load_package("demo.facepkg");
    if (pkg) {
        fl_face *f = NULL;
        CHECK_STATUS(fl_face_create(pkg, NULL, &f), FL_E_CONTEXT);
        fl_package_free(pkg);
    }
    return FL_TEST_REPORT();
}
