/* test_fast_paths.c: the CPU path at real-time cost (issue 7) gives the references' results.
 *  - sparse compose (packed half-float texels, both kernels) == fl_compose_cpu bit for bit on
 *    real packages' maps and on maps with A other than 0 / 1, and
 *    the sparse interpolation == fl_interp_cpu;
 *  - the quantised layout (the face's default) within its stated bound of fl_compose_cpu:
 *    |ΔE| ≤ Σ_i |a_i|·err_i + float rounding, err_i ≤ the tolerance, A exact;
 *  - the tiled skin-sim step == fl_sim_step_cpu while awake; at rest tiles sleep (no work),
 *    a change of E wakes only the tiles around it, and the result stays with the reference;
 *  - the CPU displacement (AVX2) == fl_displace_cpu bit for bit on every LOD;
 *  - every stage gives the same bits on 1 and 2 threads (compose, interp, sim, displace,
 *    through the face object).
 * No GL needed except for the face-level check. Speed is the benchmark's business. */
#include "facelib.h"
#include "fl_test.h"
#include "fl_displace_simd.h"
#include "fl_threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>


/* the package's map pixels and regions, by map index (freed by the caller) */
static void package_maps(const fl_package *pkg, const float ***maps, int **reg)
{
    int n = fl_package_map_count(pkg);
    *maps = calloc((size_t)n + 1, sizeof **maps);
    *reg = calloc((size_t)n * 4 + 4, sizeof(int));
    for (int i = 0; i < n; i++) {
        fl_map_info info;
        fl_package_map_info(pkg, i, &info);
        memcpy(*reg + 4 * i, info.region, sizeof info.region);
        (*maps)[i] = fl_package_map_pixels(pkg, i);
    }
}

static double max_abs_diff(const float *a, const float *b, size_t n, size_t *bits_differ)
{
    double m = 0;
    size_t d = 0;
    for (size_t i = 0; i < n; i++) {
        double e = fabs((double)a[i] - (double)b[i]);
        if (!(e == e)) e = INFINITY;
        if (e > m) m = e;
        d += memcmp(a + i, b + i, sizeof(float)) != 0;
    }
    if (bits_differ) *bits_differ = d;
    return m;
}

static double max_abs(const float *a, size_t n)
{
    double m = 0;
    for (size_t i = 0; i < n; i++) m = fmax(m, fabs(a[i]));
    return m;
}

/* The CPU path's displacement (AVX2 where the CPU has it, threads) == fl_displace_cpu, the plain
 * C reference, bit for bit, on each LOD of a real package under a composed map. */
static void check_displace(const fl_package *pkg, const char *name, int w, int h, const float *map, fl_threads *two)
{
    for (int lod = 0; lod < fl_package_lod_count(pkg); lod++) {
        fl_mesh_view m;
        fl_displace_rings r;
        if (fl_package_lod(pkg, lod, &m) || fl_displace_rings_build(&m, &r)) { CHECK(0); return; }
        size_t n3 = (size_t)m.vertex_count * 3;
        float *p0 = malloc(n3 * 4), *n0 = malloc(n3 * 4), *p1 = malloc(n3 * 4), *n1 = malloc(n3 * 4), *p2 = malloc(n3 * 4),
              *n2 = malloc(n3 * 4), *sums = malloc(((size_t)r.group_count + 1) * 16);
        fl_displace_cpu(&m, &r, w, h, map, p0, n0);
        fl_displace_cpu_threads(&m, &r, w, h, map, p1, n1, sums, NULL);
        fl_displace_cpu_threads(&m, &r, w, h, map, p2, n2, sums, two);
        size_t dp1 = 0, dn1 = 0, dp2 = 0, dn2 = 0, moved = 0;
        max_abs_diff(p0, p1, n3, &dp1), max_abs_diff(n0, n1, n3, &dn1);
        max_abs_diff(p0, p2, n3, &dp2), max_abs_diff(n0, n2, n3, &dn2);
        for (size_t i = 0; i < n3; i++) moved += p0[i] != m.positions[i];
        printf("  %s lod %d (%u vertices, %s): displace vs reference %zu positions, %zu normals differ; 2 threads %zu, %zu "
               "(%zu coordinates moved)\n", name, lod, m.vertex_count, fl_displace_avx2_usable() ? "AVX2" : "plain C", dp1, dn1,
               dp2, dn2, moved);
        CHECK(moved > 0);
        CHECK_EQ_INT(dp1, 0);
        CHECK_EQ_INT(dn1, 0);
        CHECK_EQ_INT(dp2, 0);
        CHECK_EQ_INT(dn2, 0);
        free(p0), free(n0), free(p1), free(n1), free(p2), free(n2), free(sums);
        fl_displace_rings_free(&r);
    }
}

/* weights: a few off, some negative, some above 1 */
static void weights_for(int n, int seed, float *w)
{
    int any = 0;
    for (int i = 0; i < n; i++) {
        int r = (i * 37 + seed * 11 + 7) % 17;
        w[i] = r < 5 ? 0.0f : (float)(r - 8) / 6.0f;
        any |= w[i] != 0.0f;
    }
    if (!any && n > 0) w[seed % n] = 0.75f;
}

/* every compose kernel this CPU has against the reference result; returns how many ran */
static int kernels_vs(const fl_sparse_maps *s, const float *wt, const float *dense, float *scratch, size_t nf, size_t differ[3])
{
    int ran = 0;
    for (int k = 0; k < 3; k++) {
        memset(scratch, 0, nf * sizeof(float));
        differ[k] = 0;
        if (fl_compose_sparse_kernel(s, wt, scratch, k)) max_abs_diff(dense, scratch, nf, &differ[k]), ran++;
    }
    CHECK(ran >= 1);
    return ran;
}

static void test_sparse_compose(const char *name)
{
    fl_package *pkg = fl_test_load_package(name);
    if (!pkg) return;
    int w, h, n = fl_package_map_count(pkg);
    fl_package_map_size(pkg, &w, &h);
    size_t nf = (size_t)w * h * 4;
    const float **maps;
    int *reg;
    package_maps(pkg, &maps, &reg);
    fl_sparse_maps *s = NULL;
    fl_threads *two = NULL;
    CHECK_STATUS(fl_sparse_maps_build(w, h, n, maps, reg, &s), FL_OK);
    CHECK_STATUS(fl_threads_create(2, &two), FL_OK);
    float *dense = malloc(nf * 4), *sp1 = calloc(nf, 4), *sp2 = calloc(nf, 4), *sp3 = calloc(nf, 4), *wt = calloc((size_t)n + 1, 4);
    size_t map_tiles = 0, tiles = 0;
    fl_sparse_maps_counts(s, &map_tiles, &tiles);
    size_t all = (size_t)((w + 7) / 8) * ((h + 7) / 8);
    printf("  %s: %d maps %dx%d: %zu map tiles stored (%.1f%% of dense), %zu of %zu output tiles, %.2f MB\n", name, n, w,
           h, map_tiles, 100.0 * map_tiles / ((double)all * n), tiles, all, fl_sparse_maps_bytes(s) / 1048576.0);
    CHECK(map_tiles > 0 && tiles <= all);
    for (int seed = 0; seed < 3 && s; seed++) {
        weights_for(n, seed, wt);
        fl_compose_cpu(w, h, n, maps, reg, wt, dense);
        fl_compose_sparse(s, wt, NULL, sp1);   /* over the previous result: every touched tile is rewritten */
        fl_compose_sparse(s, wt, two, sp2);
        size_t differ = 0, differ2 = 0, differ3[3] = {0};
        double e = max_abs_diff(dense, sp1, nf, &differ), mx = max_abs(dense, nf);
        max_abs_diff(sp1, sp2, nf, &differ2);
        int ran = kernels_vs(s, wt, dense, sp3, nf, differ3);
        printf("  %s weights %d: sparse vs dense max |diff| %.3g (max |E| %.3g), %zu floats differ; 2 threads: %zu differ; "
               "kernels C / AVX2 / AVX-512: %zu / %zu / %zu differ (ran: %d)\n", name, seed, e, mx, differ, differ2,
               differ3[0], differ3[1], differ3[2], ran);
        CHECK(mx > 0);
        CHECK_EQ_INT(differ, 0);   /* same operations in the same order: bit-equal (no FMA) */
        CHECK_EQ_INT(differ2, 0);
        for (int k = 0; k < 3; k++) CHECK_EQ_INT(differ3[k], 0);
    }
    check_displace(pkg, name, w, h, dense, two);
    /* interpolation over the touched tiles == fl_interp_cpu (keys composed sparsely) */
    float *keys[4];
    for (int k = 0; k < 4; k++) {
        keys[k] = calloc(nf, 4);
        weights_for(n, 5 + k, wt);
        fl_compose_sparse(s, wt, NULL, keys[k]);
    }
    const float c[4] = {-0.0625f, 0.5625f, 0.5625f, -0.0625f};
    float *i1 = calloc(nf, 4), *i2 = calloc(nf, 4);
    fl_interp_cpu((size_t)w * h, (const float *const *)keys, c, dense);
    fl_interp_sparse(s, (const float *const *)keys, c, NULL, i1);
    fl_interp_sparse(s, (const float *const *)keys, c, two, i2);
    size_t d1 = 0, d2 = 0;
    max_abs_diff(dense, i1, nf, &d1);
    max_abs_diff(i1, i2, nf, &d2);
    printf("  %s interp: sparse vs dense %zu floats differ, 2 threads %zu\n", name, d1, d2);
    CHECK_EQ_INT(d1, 0);
    CHECK_EQ_INT(d2, 0);
    for (int k = 0; k < 4; k++) free(keys[k]);
    free(i1), free(i2);
    fl_threads_destroy(two);
    fl_sparse_maps_free(s);
    free(dense), free(sp1), free(sp2), free(sp3), free(wt), free(maps), free(reg);
    fl_package_free(pkg);
}

/* Quantised maps: every map's worst texel error within its tolerance, and E within
 * Σ_i |a_i|·err_i (+ the sums' float rounding) of fl_compose_cpu on every kernel and on 2
 * threads, A bit-equal. Returns the share of the bound used (worst texel). */
static double check_quantised(const char *what, int w, int h, int n, const float *const *maps, const int *reg,
                              const float *tol, const float *wt, fl_threads *two)
{
    fl_sparse_maps *q = NULL;
    CHECK_STATUS(fl_sparse_maps_build_quantised(w, h, n, maps, reg, tol, &q), FL_OK);
    if (!q) return 0;
    size_t nf = (size_t)w * h * 4, texels = (size_t)w * h;
    double bound = 0, sum_av = 0;
    for (int i = 0; i < n; i++) {
        double most = 0;
        for (size_t t = 0; t < texels; t++)
            for (int c = 0; c < 3; c++) most = fmax(most, fabs((double)maps[i][4 * t + 3] * maps[i][4 * t + c]));
        /* 8-bit within the tolerance, else 16-bit: within a 65535th of the tile's range (≤ 2·max|A·RGB|) */
        float e = fl_sparse_maps_error(q, i);
        double limit = fmax(tol[i], 2.0 * most / 65535.0 * (1.0 + 1e-3));
        CHECK_MSG(e <= limit, "%s map %d: quantisation error %g > %g (tolerance %g)", what, i, (double)e, limit, (double)tol[i]);
        bound += fabs(wt[i]) * e, sum_av += fabs(wt[i]) * most;
    }
    bound += 64.0 * sum_av / 16777216.0;   /* float rounding of both sums: ≤ n·2^-24 of Σ|a·v| each (n ≤ 64 here) */
    float *dense = malloc(nf * 4), *out = calloc(nf, 4), *out2 = calloc(nf, 4);
    fl_compose_cpu(w, h, n, maps, reg, wt, dense);
    fl_compose_sparse(q, wt, two, out2);
    double worst = 0;
    int ran = 0;
    for (int k = 0; k < 3; k++) {
        memset(out, 0, nf * 4);
        if (!fl_compose_sparse_kernel(q, wt, out, k)) continue;
        ran++;
        size_t a_differ = 0;
        for (size_t t = 0; t < nf; t++) {
            if (t % 4 == 3) { a_differ += out[t] != dense[t]; continue; }
            worst = fmax(worst, fabs((double)out[t] - dense[t]) / bound);
        }
        CHECK_EQ_INT(a_differ, 0);
    }
    CHECK(ran >= 1);
    size_t t_differ = 0;
    max_abs_diff(out, out2, nf, &t_differ);   /* the last kernel is the one fl_compose_sparse picks: threads split tiles, same bits */
    CHECK_EQ_INT(t_differ, 0);
    printf("  %s quantised: %.2f MB, worst |ΔE| %.3g of its bound %.3g\n", what,
           fl_sparse_maps_bytes(q) / 1048576.0, worst, bound);
    CHECK_MSG(worst <= 1.0, "%s: quantised E off by %.3g x its bound", what, worst);
    fl_sparse_maps_free(q);
    free(dense), free(out), free(out2);
    return worst;
}

static void test_quantised_compose(const char *name)
{
    fl_package *pkg = fl_test_load_package(name);
    if (!pkg) return;
    int w, h, n = fl_package_map_count(pkg);
    fl_package_map_size(pkg, &w, &h);
    const float **maps;
    int *reg;
    package_maps(pkg, &maps, &reg);
    float *tol = calloc((size_t)n + 1, 4), *wt = calloc((size_t)n + 1, 4);
    for (int i = 0; i < n; i++) {
        fl_map_info info;
        fl_package_map_info(pkg, i, &info);
        tol[i] = FL_COMPOSE_TOLERANCE * info.max_displacement;
    }
    fl_threads *two = NULL;
    CHECK_STATUS(fl_threads_create(2, &two), FL_OK);
    for (int seed = 0; seed < 2; seed++) {
        weights_for(n, seed, wt);
        check_quantised(name, w, h, n, maps, reg, tol, wt, two);
    }
    fl_sparse_maps *q = NULL;
    tol[0] = -1.0f;
    CHECK_STATUS(fl_sparse_maps_build_quantised(w, h, n, maps, reg, tol, &q), FL_E_ARGUMENT);
    CHECK(q == NULL);
    fl_threads_destroy(two);
    free(tol), free(wt), free(maps), free(reg);
    fl_package_free(pkg);
}

/* Maps a bake does not write (A neither 0 nor 1, negative A, regions that cut tiles, a map
 * size that is not a multiple of the tile): the sparse kernels keep A for such tiles and must
 * still give fl_compose_cpu's bits. */
static void test_sparse_compose_alpha(void)
{
    enum { W = 45, H = 27, N = 3 };
    float *maps[N];
    const int reg[4 * N] = {0, 0, W - 1, H - 1, 3, 5, 30, 20, -4, 9, W + 3, H - 1};
    for (int i = 0; i < N; i++) {
        maps[i] = calloc((size_t)W * H * 4, sizeof(float));
        for (int t = 0; t < W * H; t++) {
            int r = (t * 7 + i * 13) % 11;
            float *p = maps[i] + 4 * t;
            p[0] = (float)(t % 17) * 0.375f - 2.0f, p[1] = (float)(t % 5) * 1.25f, p[2] = -(float)(t % 3) * 0.6875f;   /* exact in half */
            p[3] = r < 4 ? 0.0f : r < 8 ? 1.0f : r < 10 ? 0.375f : -0.5f;
            if (i == 1) p[3] = r < 5 ? 0.0f : 1.0f;   /* a map with A in {0, 1}: RGB only */
        }
    }
    fl_sparse_maps *s = NULL;
    CHECK_STATUS(fl_sparse_maps_build(W, H, N, (const float *const *)maps, reg, &s), FL_OK);
    size_t nf = (size_t)W * H * 4, d1 = 1, d2 = 1;
    float *dense = malloc(nf * 4), *sp1 = calloc(nf, 4), *sp2 = calloc(nf, 4);
    const float wt[N] = {0.8f, -1.25f, 0.5f};
    fl_compose_cpu(W, H, N, (const float *const *)maps, reg, wt, dense);
    fl_compose_sparse(s, wt, NULL, sp1);
    size_t dk[3] = {0};
    kernels_vs(s, wt, dense, sp2, nf, dk);
    max_abs_diff(dense, sp1, nf, &d1);
    d2 = dk[0] + dk[1] + dk[2];
    printf("  fractional/negative A, %dx%d: fast path %zu floats differ; kernels C / AVX2 / AVX-512 %zu / %zu / %zu (max |E| %.3g)\n",
           W, H, d1, dk[0], dk[1], dk[2], max_abs(dense, nf));
    CHECK(max_abs(dense, nf) > 0);
    CHECK_EQ_INT(d1, 0);
    CHECK_EQ_INT(d2, 0);
    const float tol[N] = {0.01f, 0.0f, 0.05f};   /* 0: every tile 16-bit */
    check_quantised("fractional/negative A", W, H, N, (const float *const *)maps, reg, tol, wt, NULL);
    fl_sparse_maps_free(s);
    for (int i = 0; i < N; i++) free(maps[i]);
    free(dense), free(sp1), free(sp2);
}

/* The skin on one package's charts: grid step vs the reference; sleep and wake. */
static void test_sim_grid(const char *name)
{
    fl_package *pkg = fl_test_load_package(name);
    if (!pkg) return;
    int w, h, n = fl_package_map_count(pkg);
    fl_package_map_size(pkg, &w, &h);
    size_t texels = (size_t)w * h, nf = texels * 4;
    float *cov = calloc(texels, 4), *chart = calloc(texels, 4), *wt = calloc((size_t)n + 1, 4);
    const float **maps;
    int *reg;
    package_maps(pkg, &maps, &reg);
    for (int i = 0; i < n; i++)
        for (size_t t = 0; t < texels; t++) if (maps[i][4 * t + 3] > 0) cov[t] = 1;
    fl_sim_chart_ids(w, h, cov, chart);
    fl_sim_params p;
    fl_sim_default_params(&p);
    float *E = calloc(nf, 4), *R[3], *G[3], *G2[3], *Z[3];
    for (int k = 0; k < 3; k++) R[k] = calloc(nf, 4), G[k] = calloc(nf, 4), G2[k] = calloc(nf, 4), Z[k] = calloc(nf, 4);
    fl_sim_grid *g = NULL, *g2 = NULL, *gz = NULL;
    fl_threads *two = NULL;
    CHECK_STATUS(fl_sim_grid_create(w, h, chart, &g), FL_OK);
    CHECK_STATUS(fl_sim_grid_create(w, h, chart, &g2), FL_OK);
    CHECK_STATUS(fl_sim_grid_create(w, h, chart, &gz), FL_OK);
    CHECK_STATUS(fl_threads_create(2, &two), FL_OK);
    if (!g || !g2 || !gz) goto out;
    /* at rest on 0, then a step to an expression: the skin lags, then settles */
    weights_for(n, 1, wt);
    fl_compose_cpu(w, h, n, maps, reg, wt, E);
    double mx = max_abs(E, nf), tol = 1e-5 * mx;   /* well above float rounding of |E| */
    float hdt = 1.0f / 240.0f;
    int cur = 0, stepped_first = 0, stepped_last = -1, worst_bits = 0;
    size_t exact_bits = 0;
    double worst_ref = 0, worst_exact = 0;
    const int ref_steps = 60;   /* the dense reference is the slow part: compare over the first 60 */
    for (int s = 0; s < 300; s++) {
        int next = (cur + 1) % 3, prev = (cur + 2) % 3;
        int a = fl_sim_grid_step(g, &p, hdt, (float)tol, E, G[cur], G[prev], G[next], NULL);
        int b = fl_sim_grid_step(g2, &p, hdt, (float)tol, E, G2[cur], G2[prev], G2[next], two);
        CHECK_EQ_INT(a, b);
        size_t d = 0, dz = 0;
        max_abs_diff(G[next], G2[next], nf, &d);
        if (d) worst_bits = 1;
        if (s < ref_steps) {
            fl_sim_step_cpu(w, h, &p, hdt, chart, E, R[cur], R[prev], R[next]);
            fl_sim_grid_step(gz, &p, hdt, 0.0f, E, Z[cur], Z[prev], Z[next], two);   /* sleeps only exactly at rest */
            worst_exact = fmax(worst_exact, max_abs_diff(Z[next], R[next], nf, &dz));
            exact_bits += dz;
            worst_ref = fmax(worst_ref, max_abs_diff(G[next], R[next], nf, NULL));
        }
        if (s == 0) stepped_first = a;
        stepped_last = a;
        cur = next;
    }
    /* The plain C step has the reference's operations: the same bits. The AVX-512 step writes
     * the spring force through X = D − E (one FMA per spring): F rounds differently, and enters
     * D scaled by h²/m. Measured: 1.5e-8 (synthetic), 3.6e-7 (demo, max |E| 1.1: ~3 float ulps)
     * over 60 sub-steps; bound 2e-6 of max |E| (test_face holds GL vs CPU to 1e-3). */
    double exact_bound = fl_sim_fast_step_exact() ? 0.0 : 2e-6 * mx;
    printf("  %s sim, tol 0: max |grid - reference| %.3g over 60 sub-steps, %zu floats differ (bound %.3g, %s step)\n",
           name, worst_exact, exact_bits, exact_bound, fl_sim_fast_step_exact() ? "plain C" : "AVX-512");
    CHECK_MSG(worst_exact <= exact_bound, "tiled step (tol 0) vs fl_sim_step_cpu: max diff %.3g > %.3g", worst_exact,
              exact_bound);
    if (exact_bound == 0.0) CHECK_EQ_INT(exact_bits, 0);
    CHECK_MSG(!worst_bits, "1 and 2 threads differ");
    int tiles = fl_sim_grid_tiles(g);
    printf("  %s sim: %d chart tiles; stepped %d at the first sub-step, %d after 300 (asleep %d); "
           "max |grid - reference| over 60 sub-steps %.3g (max |E| %.3g)\n", name, tiles, stepped_first, stepped_last,
           tiles - fl_sim_grid_awake(g), worst_ref, mx);
    CHECK_EQ_INT(stepped_first, tiles);
    CHECK_EQ_INT(stepped_last, 0);   /* all at rest: a held expression costs nothing */
    CHECK(worst_ref <= 1e-4 * mx);
    /* one map changes: only tiles near it wake */
    int one = -1;
    for (int i = 0; i < n && one < 0; i++) if (wt[i] != 0.0f && reg[4 * i + 2] - reg[4 * i] < w / 3) one = i;
    if (one >= 0) {
        wt[one] *= 0.5f;
        fl_compose_cpu(w, h, n, maps, reg, wt, E);
        fl_sim_grid_wake(g, E, G[cur]);
        int awake = fl_sim_grid_awake(g), next = (cur + 1) % 3, prev = (cur + 2) % 3;
        int a = fl_sim_grid_step(g, &p, hdt, (float)tol, E, G[cur], G[prev], G[next], NULL);
        printf("  %s sim: map %d changed: %d tiles woke, %d stepped (of %d)\n", name, one, awake, a, tiles);
        CHECK(awake > 0 && a >= awake && a < tiles);
    }
out:
    fl_threads_destroy(two);
    fl_sim_grid_free(g), fl_sim_grid_free(g2), fl_sim_grid_free(gz);
    for (int k = 0; k < 3; k++) free(R[k]), free(G[k]), free(G2[k]), free(Z[k]);
    free(E), free(cov), free(chart), free(wt), free(maps), free(reg);
    fl_package_free(pkg);
}

/* the demo package, a GL context for its faces and its maps' float count; NULL (skipped) without them */
static fl_package *demo_with_context(fl_gl_context **ctx, size_t *nf)
{
    fl_package *pkg = fl_test_load_package("demo.facepkg");
    if (!pkg) return NULL;
    if (fl_gl_context_create(FL_GL_OSMESA | FL_GL_EGL, 16, 16, ctx)) {
        SKIP("no GL context: %s", fl_last_error());
        fl_package_free(pkg);
        return NULL;
    }
    int w, h;
    fl_package_map_size(pkg, &w, &h);
    *nf = (size_t)w * h * 4;
    return pkg;
}

/* Through the face: the CPU path on 1 and 2 threads gives the same map and vertices. */
static void test_face_threads(void)
{
    fl_gl_context *ctx = NULL;
    size_t nf = 0;
    fl_package *pkg = demo_with_context(&ctx, &nf);
    if (!pkg) return;
    fl_mesh_view m;
    fl_package_lod(pkg, 0, &m);
    fl_face_options o1 = {0}, o2 = {0};
    o1.cpu = o2.cpu = 1, o1.simulate = o2.simulate = 1, o1.keep_pixels = o2.keep_pixels = 1;
    o1.threads = 1, o2.threads = 2;
    fl_face *f1 = NULL, *f2 = NULL;
    CHECK_STATUS(fl_face_create(pkg, &o1, &f1), FL_OK);
    CHECK_STATUS(fl_face_create(pkg, &o2, &f2), FL_OK);
    if (f1 && f2) {
        int n = fl_face_weight_count(f1);
        float *wt = calloc((size_t)n, 4), *a = malloc(nf * 4), *b = malloc(nf * 4);
        float *p1 = malloc(m.vertex_count * 12), *n1 = malloc(m.vertex_count * 12);
        float *p2 = malloc(m.vertex_count * 12), *n2 = malloc(m.vertex_count * 12);
        for (int fr = 0; fr < 8; fr++) {   /* live weights */
            for (int i = 0; i < n; i++) wt[i] = 0.5f + 0.5f * sinf(0.7f * (float)fr + (float)i);
            fl_face_set_weights(f1, wt), fl_face_set_weights(f2, wt);
            CHECK_STATUS(fl_face_update(f1, 1.0f / 60), FL_OK);
            CHECK_STATUS(fl_face_update(f2, 1.0f / 60), FL_OK);
        }
        for (int k = 0; k < 2; k++) {   /* keys */
            for (int i = 0; i < n; i++) wt[i] = (float)((i + k) % 3 == 0);
            fl_face_key(f1, 1.0f + 0.2f * (float)k, wt), fl_face_key(f2, 1.0f + 0.2f * (float)k, wt);
        }
        for (int fr = 0; fr < 6; fr++) fl_face_update(f1, 1.0f / 30), fl_face_update(f2, 1.0f / 30);
        CHECK_STATUS(fl_face_read_map(f1, a), FL_OK);
        CHECK_STATUS(fl_face_read_map(f2, b), FL_OK);
        CHECK_STATUS(fl_face_displaced(f1, p1, n1), FL_OK);
        CHECK_STATUS(fl_face_displaced(f2, p2, n2), FL_OK);
        size_t dm = 0, dp = 0, dn = 0;
        max_abs_diff(a, b, nf, &dm);
        max_abs_diff(p1, p2, (size_t)m.vertex_count * 3, &dp);
        max_abs_diff(n1, n2, (size_t)m.vertex_count * 3, &dn);
        printf("  face, 1 vs 2 threads: %zu map floats, %zu positions, %zu normals differ (max |map| %.3g)\n", dm, dp, dn,
               max_abs(a, nf));
        CHECK(max_abs(a, nf) > 0);
        CHECK_EQ_INT(dm, 0);
        CHECK_EQ_INT(dp, 0);
        CHECK_EQ_INT(dn, 0);
        free(wt), free(a), free(b), free(p1), free(n1), free(p2), free(n2);
    }
    fl_face_destroy(f1), fl_face_destroy(f2);
    fl_gl_context_destroy(ctx);
    fl_package_free(pkg);
}

/* The face's opt-in quantised maps (fl_face_options.compose_quantised): E within Σ|a_i|·tolerance_i
 * of the exact face's (no simulation: the map is E), and quantised for real where the CPU has
 * the kernel. */
static void test_face_quantised(void)
{
    fl_gl_context *ctx = NULL;
    size_t nf = 0;
    fl_package *pkg = demo_with_context(&ctx, &nf);
    if (!pkg) return;
    fl_face_options ox = {0}, oq = {0};
    ox.cpu = oq.cpu = 1, ox.keep_pixels = oq.keep_pixels = 1, oq.compose_quantised = 1;
    fl_face *fx = NULL, *fq = NULL;
    CHECK_STATUS(fl_face_create(pkg, &ox, &fx), FL_OK);
    CHECK_STATUS(fl_face_create(pkg, &oq, &fq), FL_OK);
    if (fx && fq) {
        int n = fl_face_weight_count(fx);
        float *wt = calloc((size_t)n + 1, 4), *a = malloc(nf * 4), *b = malloc(nf * 4);
        double bound = 0;
        for (int i = 0; i < n; i++) {
            fl_map_info info;
            fl_package_map_info(pkg, i, &info);
            wt[i] = 0.4f + 0.15f * (float)i;
            bound += fabs(wt[i]) * FL_COMPOSE_TOLERANCE * info.max_displacement * (1.0 + 1e-3) + fabs(wt[i]) * info.max_displacement * 4e-6;
        }
        CHECK_STATUS(fl_face_set_weights(fx, wt), FL_OK);
        CHECK_STATUS(fl_face_set_weights(fq, wt), FL_OK);
        CHECK_STATUS(fl_face_update(fx, 1.0f / 60), FL_OK);
        CHECK_STATUS(fl_face_update(fq, 1.0f / 60), FL_OK);
        CHECK_STATUS(fl_face_read_map(fx, a), FL_OK);
        CHECK_STATUS(fl_face_read_map(fq, b), FL_OK);
        size_t differ = 0;
        double e = max_abs_diff(a, b, nf, &differ);
        printf("  face, quantised vs exact maps: max |ΔE| %.3g (bound %.3g), %zu floats differ (quantised kernel: %s)\n", e, bound,
               differ, fl_compose_quantised_fast() ? "yes" : "no, exact halves");
        CHECK(max_abs(a, nf) > 0);
        CHECK(e <= bound);
        CHECK(fl_compose_quantised_fast() ? differ > 0 : differ == 0);
        free(wt), free(a), free(b);
    }
    fl_face_destroy(fx), fl_face_destroy(fq);
    fl_gl_context_destroy(ctx);
    fl_package_free(pkg);
}

int main(void)
{
    const char *pkgs[3] = {"synth/synthetic-half.facepkg", "demo.facepkg", "ict.facepkg"};
    for (int i = 0; i < 3; i++) {
        test_sparse_compose(pkgs[i]);
        test_quantised_compose(pkgs[i]);
        if (i < 2) test_sim_grid(pkgs[i]);   /* ICT's 512² reference sub-steps would cost ~10 s more: demo's atlas suffices */
    }
    RUN(test_sparse_compose_alpha);
    RUN(test_face_threads);
    RUN(test_face_quantised);
    return FL_TEST_REPORT();
}
