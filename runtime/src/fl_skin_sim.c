/* fl_skin_sim.c: stage 3, the skin simulation (docs/DESIGN.md §4.3): a mass-spring grid over the
 * texels of each UV chart, integrated in the Verlet form whose rest state is D = E. CPU
 * reference and GL pass (skin_sim.frag; ping-pong textures are the caller's: the face). */
#include "fl_gl.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

void fl_sim_default_params(fl_sim_params *p)
{
    memset(p, 0, sizeof *p);
    p->elasticity = 0.2f;
    p->damping = 0.3f;
    p->k_struct = 20.0f;
    p->k_shear = 10.0f;
    p->k_flex = 5.0f;
    p->mass = 1.0f;
    p->max_move = 0.0f;
    p->min_substeps = 1;
    p->rate = 240.0f;
    p->max_substeps = 32;
}

/* e and c are given per reference sub-step of 1/rate s. A sub-step of h = r/rate integrates
 * the per-texel pull toward E in closed form (issue 7): with E held, r reference sub-steps
 * of the uniform mode, x' = (1 + γ − e)·x − γ·x_prev with roots z1, z2, give exactly
 *   x(t + h) = (z1^r + z2^r)·x(t) − (z1·z2)^r·x(t − h),
 * which is the same two-term sub-step with γ_h = γ^r and e_h = 1 + γ_h − (z1^r + z2^r). So the
 * GL shader, the plain C and the SIMD steps keep their form (and two buffers of history), and
 * only the springs stay explicit: a 60 Hz frame is one stable sub-step where e·r² was not. */
void fl_sim_substep_coefficients(const fl_sim_params *p, float h, float *e_h, float *gamma_h)
{
    float r = p->rate > 0.0f ? h * p->rate : 1.0f;
    double g = 1.0 - (double)p->damping, b = 1.0 + g - (double)p->elasticity, disc = b * b - 4.0 * g;
    if (r == 1.0f) {   /* §4.3's formula exactly */
        *e_h = p->elasticity;
        *gamma_h = 1.0f - p->damping;
    } else if (r < 1.0f || (disc >= 0.0 && b < 0.0)) {
        /* finer than the reference (fl_sim_substeps_for: no fraction of a step to match), or
         * negative real roots (e > 1 + γ + 2√γ, outside the documented range): the pull as a spring */
        *e_h = p->elasticity * r * r;
        *gamma_h = powf(1.0f - p->damping, r);
    } else {
        double sum;   /* z1^r + z2^r */
        if (disc < 0.0) {   /* z = ρ·e^{±iθ}: 2ρ^r·cos(rθ) */
            double rho = sqrt(g), c = b / (2.0 * rho);
            sum = 2.0 * pow(rho, r) * cos(r * acos(c < -1.0 ? -1.0 : c > 1.0 ? 1.0 : c));
        } else {   /* two real roots in [0, 1) */
            double s = sqrt(disc), z2 = (b - s) / 2.0;
            sum = pow((b + s) / 2.0, r) + pow(z2 > 0.0 ? z2 : 0.0, r);
        }
        double P = pow(g, r);
        *e_h = (float)(1.0 + P - sum);
        *gamma_h = (float)P;
    }
}

static int stable(const fl_sim_params *p, float dt, int n)
{
    /* a = e_h + (h²/m)·λ ≤ 1.5·(1 + γ_h) for the largest eigenvalue λ of the stiffness-weighted
     * spring Laplacian, λmax ≤ 2 × (sum over one texel's 12 springs): x' = (1 + γ_h − a)·x − γ_h·x_prev
     * is stable for a < 2·(1 + γ_h) (and e_h > 0: (1 − z1^r)(1 − z2^r) > 0). */
    float h = dt / (float)n, e_h, g_h;
    fl_sim_substep_coefficients(p, h, &e_h, &g_h);
    float lmax = 2.0f * 4.0f * (p->k_struct + p->k_shear + p->k_flex);
    return e_h + h * h / p->mass * lmax <= 1.5f * (1.0f + g_h);
}

int fl_sim_substeps(const fl_sim_params *p, float dt)
{
    int n = p->min_substeps > 0 ? p->min_substeps : 1;
    if (!(dt > 0.0f)) return n;
    /* For stability only (issue 7): at 60 Hz with the defaults 1 sub-step (r = 4: e_h 1.50 +
     * springs 0.08 ≤ 1.86), where h ≤ 1/rate took 4 and e·r² took 2. With E held the uniform
     * mode is the reference's exactly (envelope and frequency); the springs are explicit. */
    while (n < 4096 && !stable(p, dt, n)) n++;
    return n;
}

int fl_sim_substeps_for(const fl_sim_params *p, float dt, float expected)
{
    int n = fl_sim_substeps(p, dt);
    if (!(expected > 0.0f) || !(p->max_move > 0.0f) || !(p->rate > 0.0f) || !(dt > 0.0f)) return n;
    /* A held error X of the uniform mode moves at most sqrt(e_h)·X per sub-step (its energy only
     * decays), e_h = e·(h·rate)²: so sqrt(e)·(dt·rate/n)·X ≤ 0.9·max_move keeps the clamp idle. */
    float need = sqrtf(p->elasticity) * dt * p->rate * expected / (0.9f * p->max_move);
    int cap = p->max_substeps > 0 ? p->max_substeps : 4096;
    int m = need < (float)cap ? (int)ceilf(need) : cap;
    return m > n ? m : n;
}

float fl_sim_decay(const fl_sim_params *p, float dt)
{
    /* Per reference sub-step the uniform mode obeys x' = (1 + γ − e)·x − γ·x_prev; its slower
     * root's modulus bounds how fast an error's envelope shrinks. */
    double g = 1.0 - p->damping, b = 1.0 + g - p->elasticity, disc = b * b - 4.0 * g;
    double rho = disc < 0.0 ? sqrt(g) : (fabs(b) + sqrt(disc)) / 2.0;
    double steps = p->rate > 0.0f ? (double)dt * p->rate : 1.0;
    return (float)pow(rho < 1.0 ? rho : 1.0, steps);
}

int fl_sim_chart_ids(int w, int h, const float *coverage, float *ids)
{
    size_t n = (size_t)w * (size_t)h;
    int *stack = malloc(n * sizeof *stack);
    if (!stack) return -1;
    for (size_t i = 0; i < n; i++) ids[i] = 0.0f;
    int next = 0;
    for (size_t s = 0; s < n; s++) {
        if (coverage[s] <= 0.0f || ids[s] != 0.0f) continue;
        /* Flood fill one chart (4-connected). Ids stay exact in float up to 2^24 charts. */
        ids[s] = (float)++next;
        size_t top = 0;
        stack[top++] = (int)s;
        while (top) {
            int i = stack[--top], x = i % w, y = i / w;
            const int nb[4][2] = {{x + 1, y}, {x - 1, y}, {x, y + 1}, {x, y - 1}};
            for (int k = 0; k < 4; k++) {
                int qx = nb[k][0], qy = nb[k][1];
                if (qx < 0 || qy < 0 || qx >= w || qy >= h) continue;
                size_t q = (size_t)qy * (size_t)w + (size_t)qx;
                if (coverage[q] > 0.0f && ids[q] == 0.0f) {
                    ids[q] = (float)next;
                    stack[top++] = (int)q;
                }
            }
        }
    }
    free(stack);
    return next;
}

static const int OFF[12][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}, {1, 1}, {-1, 1}, {1, -1}, {-1, -1},
                               {2, 0}, {-2, 0}, {0, 2}, {0, -2}};

void fl_sim_step_cpu(int w, int h, const fl_sim_params *p, float h_dt, const float *chart,
                     const float *E, const float *D, const float *Dp, float *Dn)
{
    float gamma, e;
    fl_sim_substep_coefficients(p, h_dt, &e, &gamma);
    const float h2m = h_dt * h_dt / p->mass;
    const float k[3] = {p->k_struct, p->k_shear, p->k_flex};
    const float max_move = p->max_move > 0.0f ? p->max_move : INFINITY;
    for (int y = 0; y < h; y++) {
        for (int x = 0; x < w; x++) {
            size_t i = (size_t)y * (size_t)w + (size_t)x;
            const float *Ei = E + 4 * i, *Di = D + 4 * i, *Dpi = Dp + 4 * i;
            float *out = Dn + 4 * i;
            float id = chart[i];
            if (id <= 0.0f) {
                memcpy(out, Ei, 4 * sizeof(float));
                continue;
            }
            float F[3] = {0, 0, 0};
            for (int j = 0; j < 12; j++) {
                int qx = x + OFF[j][0], qy = y + OFF[j][1];
                if (qx < 0 || qy < 0 || qx >= w || qy >= h) continue;
                size_t q = (size_t)qy * (size_t)w + (size_t)qx;
                if (chart[q] != id) continue;     /* never across a chart border */
                for (int c = 0; c < 3; c++) F[c] += k[j / 4] * ((D[4 * q + c] - Di[c]) - (E[4 * q + c] - Ei[c]));
            }
            float move[3], len2 = 0.0f;
            for (int c = 0; c < 3; c++) {
                move[c] = gamma * (Di[c] - Dpi[c]);
                move[c] += e * (Ei[c] - Di[c]);
                move[c] += h2m * F[c];
                len2 += move[c] * move[c];
            }
            float len = sqrtf(len2);
            float scale = len > max_move ? max_move / len : 1.0f;
            for (int c = 0; c < 3; c++) out[c] = Di[c] + move[c] * scale;
            out[3] = Ei[3];
        }
    }
}

static fl_gl_cached_program prog;

fl_status fl_sim_step_gl(int w, int h, const fl_sim_params *p, float h_dt, unsigned chart_tex,
                         unsigned E_tex, unsigned D_tex, unsigned Dp_tex, unsigned out_tex)
{
    fl_status st = fl_gl_cached(&prog, "skin_sim", "quad.vert", "skin_sim.frag");
    if (st) return st;
    GLuint pr = prog.id;
    const GLuint tex[4] = {D_tex, Dp_tex, E_tex, chart_tex};
    static const char *const names[4] = {"u_D", "u_Dprev", "u_E", "u_chart"};
    GLuint fbo = 0;
    if ((st = fl_gl_pass_begin(pr, out_tex, w, h, 4, tex, names, &fbo))) return st;
    const float k[3] = {p->k_struct, p->k_shear, p->k_flex};
    flgl.Uniform1fv(flgl.GetUniformLocation(pr, "u_k"), 3, k);
    float e_h, g_h;
    fl_sim_substep_coefficients(p, h_dt, &e_h, &g_h);
    flgl.Uniform1f(flgl.GetUniformLocation(pr, "u_e"), e_h);
    flgl.Uniform1f(flgl.GetUniformLocation(pr, "u_gamma"), g_h);
    flgl.Uniform1f(flgl.GetUniformLocation(pr, "u_h2m"), h_dt * h_dt / p->mass);
    flgl.Uniform1f(flgl.GetUniformLocation(pr, "u_max_move"), p->max_move > 0.0f ? p->max_move : 3.0e38f);
    flgl.Uniform2i(flgl.GetUniformLocation(pr, "u_size"), w, h);
    st = fl_gl_quad_draw();
    return fl_gl_pass_end(4, fbo, st, "skin_sim");
}
