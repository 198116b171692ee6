/* test_skin_sim.c: the skin simulation's CPU reference over the documented parameter range
 * (facelib.h): a held expression settles exactly (max |D − E| → 0), a step change of
 * expression overshoots where the parameters are underdamped and settles everywhere, never
 * with NaN and never with growing energy. Springs never act across a chart border. */
#include "fl_test.h"
#include "facelib.h"
#include "fl_internal.h"   /* fl_sim_substep_coefficients */

enum { W = 14, H = 10 };
#define TEX (W * H)

static float chart[TEX];

static void make_charts(void)
{
    float cov[TEX];
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) cov[y * W + x] = x == 7 ? 0.0f : 1.0f;   /* two charts */
    CHECK_EQ_INT(fl_sim_chart_ids(W, H, cov, chart), 2);
}

/* E: a smooth bump on chart 1 (x < 7) of height `amp`; 0 elsewhere; A = 1 in the charts. */
static void bump(float *E, float amp)
{
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            float *e = E + 4 * (y * W + x);
            float r2 = (float)((x - 3) * (x - 3) + (y - 5) * (y - 5));
            float v = x < 7 ? amp * expf(-r2 / 6.0f) : 0.0f;
            e[0] = 0.3f * v, e[1] = -0.2f * v, e[2] = v, e[3] = chart[y * W + x] > 0 ? 1.0f : 0.0f;
        }
}

static double max_dev(const float *D, const float *E)
{
    double m = 0;
    for (int i = 0; i < 4 * TEX; i++) {
        if (i % 4 == 3) continue;
        double d = fabs((double)D[i] - (double)E[i]);
        if (d != d) return INFINITY;
        if (d > m) m = d;
    }
    return m;
}

static double energy(const float *D, const float *E)
{
    double s = 0;
    for (int i = 0; i < 4 * TEX; i++)
        if (i % 4 != 3) s += ((double)D[i] - E[i]) * ((double)D[i] - E[i]);
    return s;
}

static float D0[4 * TEX], D1[4 * TEX], D2[4 * TEX], E[4 * TEX];

/* Run `steps` sub-steps from (D, Dprev) toward E; report settle step, overshoot, energy. */
typedef struct run_result { int settled_at; double overshoot; int energy_grew; int nan; double peak; } run_result;

static run_result run_floor(const fl_sim_params *p, float h, int steps, double tol, double floor)
{
    run_result r = {-1, 0, 0, 0, 0};
    float *D = D1, *Dp = D0, *Dn = D2;
    double window_max = 0, prev_window_max = INFINITY;
    const int window = 400;   /* longer than the slowest mode's beat on this grid */
    int quiet = 0;
    const int peak = 4 * (5 * W + 3) + 2;   /* N component at the bump's centre */
    double x0 = (double)D[peak] - E[peak];
    for (int s = 1; s <= steps; s++) {
        fl_sim_step_cpu(W, H, p, h, chart, E, D, Dp, Dn);
        float *t = Dp; Dp = D; D = Dn; Dn = t;
        double dev = max_dev(D, E);
        if (dev == INFINITY) { r.nan = 1; return r; }
        if (dev > r.peak) r.peak = dev;
        double x = (double)D[peak] - E[peak];
        if (x0 != 0 && x * x0 < 0 && -x / x0 > r.overshoot) r.overshoot = -x / x0;
        if (r.settled_at < 0 && dev <= tol) r.settled_at = s;
        double en = energy(D, E);
        if (en > window_max) window_max = en;
        if (s % window == 0) {
            /* Below 1e-14 the sum is float rounding noise, not energy. */
            if (window_max > floor && window_max > prev_window_max * 1.001) r.energy_grew = 1;
            prev_window_max = window_max;
            window_max = 0;
        }
        quiet = dev <= tol ? quiet + 1 : 0;
        if (quiet > 50 && s % window == 0) break;   /* settled and checked: stop early */
    }
    return r;
}

static run_result run(const fl_sim_params *p, float h, int steps, double tol) { return run_floor(p, h, steps, tol, 1e-14); }

static const float grid_e[] = {0.02f, 0.3f, 1.0f};
static const float grid_c[] = {0.02f, 0.3f, 1.0f};
static const float grid_k[] = {0.0f, 10.0f, 100.0f};
static const float grid_dt[] = {1.0f / 240, 1.0f / 60, 1.0f / 10};
static const float grid_m[] = {0.1f, 1.0f, 10.0f};
#define N_OF(a) ((int)(sizeof a / sizeof a[0]))

static fl_sim_params params(float e, float c, float k, float m)
{
    fl_sim_params p;
    fl_sim_default_params(&p);
    p.elasticity = e, p.damping = c, p.mass = m;
    p.k_struct = k, p.k_shear = 0.5f * k, p.k_flex = 0.25f * k;
    p.max_move = 0.05f;   /* half a texel spacing of a 0.1-unit texel */
    return p;
}

/* A held expression: start off E (both D and D_prev), settle to it within 2500 sub-steps. */
static void test_held_settles(void)
{
    int worst = 0, cases = 0;
    for (int a = 0; a < N_OF(grid_e); a++)
    for (int b = 0; b < N_OF(grid_c); b++)
    for (int k = 0; k < N_OF(grid_k); k++)
    for (int d = 0; d < N_OF(grid_dt); d++)
    for (int mi = 0; mi < N_OF(grid_m); mi += 2) {
        fl_sim_params p = params(grid_e[a], grid_c[b], grid_k[k], grid_m[mi]);
        float h = grid_dt[d] / (float)fl_sim_substeps(&p, grid_dt[d]);
        bump(E, 1.0f);
        for (int i = 0; i < 4 * TEX; i++) D0[i] = D1[i] = E[i] + (i % 4 == 3 ? 0.0f : 0.1f * (float)((i * 7) % 5 - 2) / 2);
        run_result r = run(&p, h, 2500, 1e-5);
        cases++;
        CHECK_MSG(!r.nan && r.settled_at > 0, "e=%g c=%g k=%g dt=%g m=%g: settled_at %d max|D-E| %g",
                  grid_e[a], grid_c[b], grid_k[k], grid_dt[d], grid_m[mi], r.settled_at, max_dev(D1, E));
        if (r.settled_at > worst) worst = r.settled_at;
    }
    printf("  held expression: %d parameter sets settle to max|D-E| <= 1e-5 within %d sub-steps (bound 2500)\n",
           cases, worst);
    /* Exactly: with the defaults, D reaches E to float rounding. */
    fl_sim_params p = params(0.2f, 0.15f, 20.0f, 1.0f);
    bump(E, 1.0f);
    for (int i = 0; i < 4 * TEX; i++) D0[i] = D1[i] = E[i] + (i % 4 == 3 ? 0.0f : 0.03f);
    run_result r = run(&p, 1.0f / 60 / (float)fl_sim_substeps(&p, 1.0f / 60), 600, 1e-6);
    printf("  defaults: max|D-E| <= 1e-6 after %d sub-steps\n", r.settled_at);
    CHECK(r.settled_at > 0 && r.settled_at <= 600);
}

/* A step change: at rest on E0 = 0, the expression jumps to the bump. cut > 1 cuts every
 * frame into cut times more sub-steps (h·rate = 1/cut), as fl_sim_substeps_for does. */
static void step_change(int cut)
{
    int cases = 0, overshoots = 0, expected = 0;
    double worst_peak = 0;
    for (int a = 0; a < N_OF(grid_e); a++)
    for (int b = 0; b < N_OF(grid_c); b++)
    for (int k = 0; k < N_OF(grid_k); k++)
    for (int d = 0; d < N_OF(grid_dt); d++)
    for (int mi = 0; mi < N_OF(grid_m); mi += cut > 1 ? 2 : 1) {
        float e = grid_e[a], c = grid_c[b];
        fl_sim_params p = params(e, c, grid_k[k], grid_m[mi]);
        p.min_substeps = cut * fl_sim_substeps(&p, grid_dt[d]);
        float h = grid_dt[d] / (float)fl_sim_substeps(&p, grid_dt[d]);
        bump(E, 0.0f);
        memcpy(D0, E, sizeof E), memcpy(D1, E, sizeof E);
        bump(E, 0.5f);
        /* A sub-step's pull e_h·x below half a float ulp of D (3e-8 at 0.5) no longer moves D:
         * with sub-steps finer than the reference the error stops at 3e-8/e_h, e_h = e/cut².
         * (The face cuts finely only while a large change is expected, then D settles at r = 1.) */
        double stuck = cut > 1 ? 3e-8 * cut * cut / e : 0.0;
        run_result r = run_floor(&p, h, 2500 * cut, fmax(1e-5, 2 * stuck), fmax(1e-14, 3.0 * TEX * stuck * stuck));
        cases++;
        CHECK_MSG(!r.nan, "NaN: e=%g c=%g", e, c);
        CHECK_MSG(!r.energy_grew && r.settled_at > 0, "e=%g c=%g k=%g dt=%g m=%g: grew %d settled %d",
                  e, c, grid_k[k], grid_dt[d], grid_m[mi], r.energy_grew, r.settled_at);
        CHECK_MSG(r.peak <= 0.5 * 1.0001, "e=%g c=%g: deviation %g above the step", e, c, r.peak);
        if (r.peak > worst_peak) worst_peak = r.peak;
        /* Underdamped as the frames see it (complex roots of the sub-step's own uniform mode,
         * an envelope of at least 0.2 per sub-step): the centre must overshoot. A sub-step of
         * many reference steps samples the reference's oscillation (issue 7: exactly), so at
         * 10 Hz it may fall between frames. */
        float eh, g;
        fl_sim_substep_coefficients(&p, h, &eh, &g);
        if ((1 + g - eh) * (1 + g - eh) < 4 * g * 0.8f && g >= 0.04f && grid_k[k] == 0.0f && cut == 1) {
            expected++;
            CHECK_MSG(r.overshoot > 0.01, "e=%g c=%g dt=%g m=%g: no overshoot", e, c, grid_dt[d], grid_m[mi]);
        }
        if (r.overshoot > 0.01) overshoots++;
    }
    printf("  step change, sub-steps of 1/%d reference: %d parameter sets settle without NaN or growing energy; %d overshoot "
           "(%d required), largest |D-E| %.3g of a 0.5 step\n", cut, cases, overshoots, expected, worst_peak);
}

static void test_step_change(void) { step_change(1); }
static void test_step_change_fine(void) { step_change(3); }

/* fl_sim_substeps_for cuts frames so finely that the clamp never acts: the same step of
 * expression with and without the clamp gives bit-identical maps, and with the clamp alone
 * (the parameter-only sub-step count) the response is visibly slower. */
static void test_clamp_idle(void)
{
    for (int d = 0; d < N_OF(grid_dt); d++)
    for (int a = 0; a < N_OF(grid_e); a++)
    for (int b = 0; b < N_OF(grid_c); b++) {
        fl_sim_params p = params(grid_e[a], grid_c[b], 10.0f, 1.0f), q;
        p.max_move = 0.01f, p.max_substeps = 4096;
        q = p, q.max_move = 0.0f;   /* 0: no clamp */
        int n = fl_sim_substeps_for(&p, grid_dt[d], 0.5f);
        float h = grid_dt[d] / (float)n;
        double diff = 0;
        float A0[4 * TEX], A1[4 * TEX], B0[4 * TEX], B1[4 * TEX], N[4 * TEX];
        bump(E, 0.0f);
        memcpy(A0, E, sizeof E), memcpy(A1, E, sizeof E), memcpy(B0, E, sizeof E), memcpy(B1, E, sizeof E);
        bump(E, 0.5f);
        int frames = (int)lroundf(0.5f / grid_dt[d]);   /* half a second */
        for (int s = 0; s < frames * n; s++) {
            fl_sim_step_cpu(W, H, &p, h, chart, E, A1, A0, N), memcpy(A0, A1, sizeof N), memcpy(A1, N, sizeof N);
            fl_sim_step_cpu(W, H, &q, h, chart, E, B1, B0, N), memcpy(B0, B1, sizeof N), memcpy(B1, N, sizeof N);
            for (int i = 0; i < 4 * TEX; i++) diff = fmax(diff, fabs((double)A1[i] - B1[i]));
        }
        CHECK_MSG(diff == 0.0, "e=%g c=%g dt=%g: %d sub-steps, clamped differs by %g",
                  grid_e[a], grid_c[b], grid_dt[d], n, diff);
    }
    /* The defaults at 60 fps: the parameter-only count lets the clamp bind on a 0.5 step. */
    fl_sim_params p = params(0.2f, 0.3f, 20.0f, 1.0f);
    p.max_move = 0.01f, p.max_substeps = 4096;
    int n0 = fl_sim_substeps(&p, 1.0f / 60), n1 = fl_sim_substeps_for(&p, 1.0f / 60, 0.5f);
    printf("  0.5 step under a 0.01 clamp at 60 fps: %d sub-steps keep it idle (%d for stability alone)\n", n1, n0);
    CHECK(n1 > n0);
    p.max_substeps = 8;
    CHECK(fl_sim_substeps_for(&p, 1.0f / 60, 0.5f) == 8);   /* the cap */
    CHECK(fl_sim_substeps_for(&p, 1.0f / 60, 0.0f) == n0);  /* nothing expected: nothing added */
}

/* The reference sub-step: e and c act per 1/rate s, so cutting finer keeps the motion in
 * time. The envelope factor matches the slow root of the uniform mode. */
static void test_rate(void)
{
    fl_sim_params p = params(0.2f, 0.3f, 20.0f, 1.0f);
    CHECK(fl_sim_substeps(&p, 1.0f / 60) == 1);          /* stability only (issue 7): r = 4, the pull in closed form */
    p.rate = 0.0f;
    CHECK(fl_sim_substeps(&p, 1.0f / 60) == 1);          /* per sub-step as given: stability alone */
    p.rate = 240.0f;
    /* Uniform field (no spring acts): a held error decays like the scalar recurrence, at
     * r = 1 and at r = 1/4 to the same time within the cut's discretisation. */
    double x[2];
    double x2 = 0;   /* and at r = 4: what fl_sim_substeps picks at 60 Hz */
    for (int cut = 1; cut <= 4; cut *= 4) {
        fl_sim_params q = p;
        q.min_substeps = 4 * cut;
        float h = (1.0f / 60) / (float)fl_sim_substeps(&q, 1.0f / 60);
        for (int i = 0; i < 4 * TEX; i++) E[i] = i % 4 == 3 ? 1.0f : 0.0f, D0[i] = D1[i] = i % 4 == 3 ? 1.0f : 0.1f;
        float *D = D1, *Dp = D0, *Dn = D2;
        for (int s = 0; s < 20 * 4 * cut; s++) {   /* 20 frames */
            fl_sim_step_cpu(W, H, &q, h, chart, E, D, Dp, Dn);
            float *t = Dp; Dp = D; D = Dn; Dn = t;
        }
        x[cut == 1 ? 0 : 1] = max_dev(D, E);
    }
    {
        float h = (1.0f / 60) / (float)fl_sim_substeps(&p, 1.0f / 60);
        for (int i = 0; i < 4 * TEX; i++) E[i] = i % 4 == 3 ? 1.0f : 0.0f, D0[i] = D1[i] = i % 4 == 3 ? 1.0f : 0.1f;
        float *D = D1, *Dp = D0, *Dn = D2;
        for (int s = 0; s < 20 * fl_sim_substeps(&p, 1.0f / 60); s++) {
            fl_sim_step_cpu(W, H, &p, h, chart, E, D, Dp, Dn);
            float *t = Dp; Dp = D; D = Dn; Dn = t;
        }
        x2 = max_dev(D, E);
    }
    double env = 0.1 * fl_sim_decay(&p, 20.0f / 60);
    printf("  uniform error 0.1 after 20 frames: %.3g (r = 1), %.3g (r = 1/4), %.3g (r = 4); envelope bound %.3g\n", x[0],
           x[1], x2, env);
    CHECK(x[0] <= 2.0 * env && x[1] <= 2.0 * env && x2 <= 2.0 * env);
    CHECK(x[0] < 0.1 && x[1] < 0.1);
    /* The closed form: from the reference's own states 4 steps apart, one r = 4 sub-step per
     * frame follows the reference (r = 1) exactly in the uniform mode, overdamped too. */
    for (int pc = 0; pc < 3; pc++) {
        fl_sim_params q = params(pc == 1 ? 0.05f : 0.2f, pc == 0 ? 0.3f : pc == 1 ? 0.02f : 0.9f, 20.0f, 1.0f);
        q.max_move = 0.0f;   /* no clamp: the first frame moves more than 0.05 */
        double ref[84], worst = 0, peak = 0;
        float a = 0.1f, b = 0.1f;   /* x_{n−1}, x_n of the reference */
        for (int s = 0; s < 84; s++) {
            float e1 = q.elasticity, g1 = 1.0f - q.damping, nx = b + g1 * (b - a) + e1 * (0.0f - b);
            ref[s] = b, a = b, b = nx;
        }
        for (int i = 0; i < 4 * TEX; i++) E[i] = i % 4 == 3 ? 1.0f : 0.0f, D0[i] = i % 4 == 3 ? 1.0f : (float)ref[0],
                                          D1[i] = i % 4 == 3 ? 1.0f : (float)ref[4];
        float *D = D1, *Dp = D0, *Dn = D2;
        CHECK_EQ_INT(fl_sim_substeps(&q, 1.0f / 60), 1);
        for (int f = 2; f <= 20; f++) {
            fl_sim_step_cpu(W, H, &q, 1.0f / 60, chart, E, D, Dp, Dn);
            float *t = Dp; Dp = D; D = Dn; Dn = t;
            worst = fmax(worst, fabs(D[0] - ref[4 * f])), peak = fmax(peak, fabs(ref[4 * f]));
        }
        printf("  e=%g c=%g: one sub-step per 60 Hz frame against 4 reference sub-steps: max diff %.3g over 19 frames "
               "(|x| up to %.3g)\n", q.elasticity, q.damping, worst, peak);
        CHECK(worst <= 1e-6 * 0.1);
    }
}

/* Springs stay inside their chart: a bump on chart 1 never moves chart 2. */
static void test_chart_border(void)
{
    fl_sim_params p = params(0.05f, 0.05f, 100.0f, 1.0f);
    bump(E, 0.0f);
    memcpy(D0, E, sizeof E), memcpy(D1, E, sizeof E);
    for (int y = 0; y < H; y++) D1[4 * (y * W + 6) + 2] = 0.4f;   /* kick chart 1's border column */
    memcpy(D0, D1, sizeof D1);
    float *D = D1, *Dp = D0, *Dn = D2;
    for (int s = 0; s < 50; s++) {
        fl_sim_step_cpu(W, H, &p, 1.0f / 60 / (float)fl_sim_substeps(&p, 1.0f / 60), chart, E, D, Dp, Dn);
        float *t = Dp; Dp = D; D = Dn; Dn = t;
    }
    double moved = 0;
    for (int y = 0; y < H; y++)
        for (int x = 8; x < W; x++) moved = fmax(moved, fabs(D[4 * (y * W + x) + 2]));
    CHECK(moved == 0.0);
    CHECK(fabs(D[4 * (5 * W + 4) + 2]) > 0.0);   /* while chart 1 itself feels the spring */
}

static void test_substeps(void)
{
    fl_sim_params p = params(1.0f, 0.02f, 100.0f, 0.1f);
    int n = fl_sim_substeps(&p, 0.1f);
    float h = 0.1f / (float)n, lmax = 2 * 4 * (100 + 50 + 25);
    CHECK(1.0f + h * h / 0.1f * lmax <= 1.5f * (1 + 0.98f) * 1.0001f);
    CHECK(n > 1);
    p.min_substeps = 50;
    CHECK(fl_sim_substeps(&p, 0.1f) >= 50);
}

int main(void)
{
    make_charts();
    RUN(test_substeps);
    RUN(test_held_settles);
    RUN(test_step_change);
    RUN(test_step_change_fine);
    RUN(test_clamp_idle);
    RUN(test_rate);
    RUN(test_chart_border);
    return FL_TEST_REPORT();
}
