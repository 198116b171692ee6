/* fl_compose.c: stage 1, the expression map E = Σ a_i·A_i·D_i (docs/DESIGN.md §4.1, eq. 7),
 * as a CPU reference and as a GL pass over a texture array of the package's maps. */
#include "fl_gl.h"

#include <string.h>

#define FL_COMPOSE_BATCH 32   /* maps per draw; must match compose.frag */

static int region_clip(const int *r, int w, int h, int *x0, int *y0, int *x1, int *y1)
{
    *x0 = r[0] < 0 ? 0 : r[0];
    *y0 = r[1] < 0 ? 0 : r[1];
    *x1 = r[2] >= w ? w - 1 : r[2];
    *y1 = r[3] >= h ? h - 1 : r[3];
    return *x0 <= *x1 && *y0 <= *y1;
}

void fl_compose_cpu(int w, int h, int n, const float *const *maps, const int *regions,
                    const float *weights, float *out)
{
    memset(out, 0, (size_t)w * (size_t)h * 4 * sizeof(float));
    for (int i = 0; i < n; i++) {
        float a = weights[i];
        int x0, y0, x1, y1;
        if (a == 0.0f || !maps[i] || !region_clip(regions + 4 * i, w, h, &x0, &y0, &x1, &y1)) continue;
        /* Only the region: the sparse part of eq. 7 that makes composition cheap. */
        for (int y = y0; y <= y1; y++) {
            const float *s = maps[i] + ((size_t)y * (size_t)w + (size_t)x0) * 4;
            float *d = out + ((size_t)y * (size_t)w + (size_t)x0) * 4;
            for (int x = x0; x <= x1; x++, s += 4, d += 4) {
                float A = s[3];
                d[0] += a * (A * s[0]);
                d[1] += a * (A * s[1]);
                d[2] += a * (A * s[2]);
                if (A > 0.0f) d[3] = 1.0f;
            }
        }
    }
}

static fl_gl_cached_program prog;

fl_status fl_compose_gl(unsigned maps_array, int w, int h, int n, const int *layers, const int *regions,
                        const float *weights, unsigned out_tex)
{
    if (w < 1 || h < 1 || n < 0 || (n > 0 && (!layers || !regions || !weights)))
        return fl_fail(FL_E_ARGUMENT, "fl_compose_gl: bad arguments");
    fl_status st = fl_gl_cached(&prog, "compose", "quad.vert", "compose.frag");
    if (st) return st;
    GLuint program = prog.id;
    GLuint fbo = 0;
    if ((st = fl_gl_fbo(out_tex, &fbo))) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, fbo);
    flgl.Viewport(0, 0, w, h);
    flgl.Disable(GL_DEPTH_TEST);
    flgl.ClearColor(0, 0, 0, 0);
    flgl.Clear(GL_COLOR_BUFFER_BIT);
    flgl.UseProgram(program);
    flgl.ActiveTexture(GL_TEXTURE0);
    flgl.BindTexture(GL_TEXTURE_2D_ARRAY, maps_array);
    flgl.Uniform1i(flgl.GetUniformLocation(program, "u_maps"), 0);
    /* Batches add through blending: RGB sums, A takes the max (coverage). */
    flgl.Enable(GL_BLEND);
    flgl.BlendEquationSeparate(GL_FUNC_ADD, GL_MAX);
    flgl.BlendFuncSeparate(GL_ONE, GL_ONE, GL_ONE, GL_ONE);
    flgl.Enable(GL_SCISSOR_TEST);
    int i = 0;
    while (i < n && !st) {
        GLint lay[FL_COMPOSE_BATCH], reg[4 * FL_COMPOSE_BATCH];
        GLfloat wt[FL_COMPOSE_BATCH];
        int k = 0, ux0 = w, uy0 = h, ux1 = -1, uy1 = -1;
        for (; i < n && k < FL_COMPOSE_BATCH; i++) {
            int x0, y0, x1, y1;
            if (weights[i] == 0.0f || !region_clip(regions + 4 * i, w, h, &x0, &y0, &x1, &y1)) continue;
            lay[k] = layers[i];
            wt[k] = weights[i];
            reg[4 * k] = x0, reg[4 * k + 1] = y0, reg[4 * k + 2] = x1, reg[4 * k + 3] = y1;
            if (x0 < ux0) ux0 = x0;
            if (y0 < uy0) uy0 = y0;
            if (x1 > ux1) ux1 = x1;
            if (y1 > uy1) uy1 = y1;
            k++;
        }
        if (k == 0) break;
        flgl.Uniform1i(flgl.GetUniformLocation(program, "u_count"), k);
        flgl.Uniform1iv(flgl.GetUniformLocation(program, "u_layer"), k, lay);
        flgl.Uniform1fv(flgl.GetUniformLocation(program, "u_weight"), k, wt);
        flgl.Uniform4iv(flgl.GetUniformLocation(program, "u_region"), k, reg);
        flgl.Scissor(ux0, uy0, ux1 - ux0 + 1, uy1 - uy0 + 1);   /* only the union of the regions */
        st = fl_gl_quad_draw();
    }
    flgl.Disable(GL_SCISSOR_TEST);
    flgl.Disable(GL_BLEND);
    flgl.BlendEquationSeparate(GL_FUNC_ADD, GL_FUNC_ADD);
    flgl.UseProgram(0);
    flgl.BindTexture(GL_TEXTURE_2D_ARRAY, 0);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    flgl.DeleteFramebuffers(1, &fbo);
    return st ? st : fl_gl_check("compose");
}
