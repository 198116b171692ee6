/* fl_interp.c: stage 2, key-frame interpolation between expression maps (docs/DESIGN.md §4.2,
 * eq. 8): every mode is a weighted sum of four keys, so one CPU loop and one GL pass serve
 * linear, Hermite (smoothstep) and Catmull-Rom alike. */
#include "fl_gl.h"

void fl_interp_coefficients(fl_interp_mode mode, const float kt[4], float t, float c[4])
{
    float t0 = kt[0], t1 = kt[1], t2 = kt[2], t3 = kt[3];
    float span = t2 - t1;
    float s = span > 0.0f ? (t - t1) / span : 1.0f;
    if (s < 0.0f) s = 0.0f;
    if (s > 1.0f) s = 1.0f;
    c[0] = c[1] = c[2] = c[3] = 0.0f;
    if (mode == FL_INTERP_LINEAR) {
        c[1] = 1.0f - s;
        c[2] = s;
        return;
    }
    float s2 = s * s, s3 = s2 * s;
    float h00 = 2 * s3 - 3 * s2 + 1, h01 = 3 * s2 - 2 * s3;   /* h01 = the smoothstep 3s² − 2s³ */
    if (mode != FL_INTERP_CATMULL_ROM || span <= 0.0f) {
        c[1] = h00;
        c[2] = h01;
        return;
    }
    /* Hermite with tangents m1 = (K2 − K0)/(t2 − t0), m2 = (K3 − K1)/(t3 − t1), scaled by
     * the span; a missing neighbour (t0 = t1 or t3 = t2) falls back to the chord. */
    float h10 = s3 - 2 * s2 + s, h11 = s3 - s2;
    c[1] = h00;
    c[2] = h01;
    if (t0 < t1) {          /* h10·span·(K2 − K0)/(t2 − t0) */
        float a = h10 * span / (t2 - t0);
        c[0] -= a;
        c[2] += a;
    } else {                /* h10·(K2 − K1) */
        c[1] -= h10;
        c[2] += h10;
    }
    if (t3 > t2) {          /* h11·span·(K3 − K1)/(t3 − t1) */
        float b = h11 * span / (t3 - t1);
        c[3] += b;
        c[1] -= b;
    } else {                /* h11·(K2 − K1) */
        c[2] += h11;
        c[1] -= h11;
    }
}

void fl_interp_cpu(size_t texels, const float *const keys[4], const float c[4], float *out)
{
    const float *k0 = keys[0], *k1 = keys[1], *k2 = keys[2], *k3 = keys[3];
    for (size_t i = 0; i < texels * 4; i += 4) {
        for (int ch = 0; ch < 3; ch++) {
            float e = c[0] * k0[i + ch];
            e += c[1] * k1[i + ch];
            e += c[2] * k2[i + ch];
            e += c[3] * k3[i + ch];
            out[i + ch] = e;
        }
        float a = k0[i + 3] > k1[i + 3] ? k0[i + 3] : k1[i + 3];
        float b = k2[i + 3] > k3[i + 3] ? k2[i + 3] : k3[i + 3];
        out[i + 3] = a > b ? a : b;
    }
}

static fl_gl_cached_program prog;

fl_status fl_interp_gl(int w, int h, const unsigned keys[4], const float c[4], unsigned out_tex)
{
    fl_status st = fl_gl_cached(&prog, "interp", "quad.vert", "interp.frag");
    if (st) return st;
    static const char *const names[4] = {"u_key0", "u_key1", "u_key2", "u_key3"};
    GLuint fbo = 0;
    if ((st = fl_gl_pass_begin(prog.id, out_tex, w, h, 4, keys, names, &fbo))) return st;
    flgl.Uniform1fv(flgl.GetUniformLocation(prog.id, "u_c"), 4, c);
    st = fl_gl_quad_draw();
    return fl_gl_pass_end(4, fbo, st, "interp");
}
