/* fl_wrinkle.c: stage 5, wrinkles (paper §7, docs/DESIGN.md §4.10): the compression of the skin
 * per texel of the final displacement map, s = −(∂D_T/∂u + ∂D_B/∂v)/2 with the derivatives
 * per unit length on the surface (texel spacing in model units), so s is a strain: 0.1 =
 * the skin there is 10% shorter. s > 0 blends in the compressed wrinkle map, s < 0 the
 * stretched one (surface.glsl). Differences never cross a chart border (chart ids, as the
 * skin springs): one-sided at a border, 0 where a texel has no neighbour in its chart.
 * CPU reference and GL pass (wrinkle.frag) with the same arithmetic. */
#include "fl_gl.h"

#include <string.h>

static float chart_at(int w, int h, const float *chart, int x, int y)
{
    return x < 0 || y < 0 || x >= w || y >= h ? -1.0f : chart[(size_t)y * (size_t)w + (size_t)x];
}

/* d/d(step) of channel c along (sx, sy) at (x, y), within chart id. */
static float diff(int w, int h, const float *chart, const float *D, int x, int y, int sx, int sy, int c, float id)
{
    int hasp = chart_at(w, h, chart, x + sx, y + sy) == id, hasm = chart_at(w, h, chart, x - sx, y - sy) == id;
    float p = hasp ? D[4 * ((size_t)(y + sy) * (size_t)w + (size_t)(x + sx)) + c] : 0.0f;
    float m = hasm ? D[4 * ((size_t)(y - sy) * (size_t)w + (size_t)(x - sx)) + c] : 0.0f;
    float o = D[4 * ((size_t)y * (size_t)w + (size_t)x) + c];
    if (hasp && hasm) return (p - m) * 0.5f;
    if (hasp) return p - o;
    if (hasm) return o - m;
    return 0.0f;
}

void fl_wrinkle_cpu(int w, int h, const float *chart, const float *D, float inv_spacing, float *s)
{
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            float id = chart[(size_t)y * (size_t)w + (size_t)x];
            float *o = s + (size_t)y * (size_t)w + (size_t)x;
            if (id <= 0.0f) { *o = 0.0f; continue; }
            /* u grows with x; v grows upwards, against the row index y */
            float dTdu = diff(w, h, chart, D, x, y, 1, 0, 0, id), dBdv = -diff(w, h, chart, D, x, y, 0, 1, 1, id);
            *o = -(dTdu + dBdv) * 0.5f * inv_spacing;
        }
}

static fl_gl_cached_program prog;

fl_status fl_wrinkle_gl(int w, int h, unsigned chart_tex, unsigned D_tex, float inv_spacing, unsigned s_tex)
{
    fl_status st = fl_gl_cached(&prog, "wrinkle", "quad.vert", "wrinkle.frag");
    if (st) return st;
    GLuint pr = prog.id;
    const GLuint tex[2] = {D_tex, chart_tex};
    static const char *const names[2] = {"u_D", "u_chart"};
    GLuint fbo = 0;
    if ((st = fl_gl_pass_begin(pr, s_tex, w, h, 2, tex, names, &fbo))) return st;
    flgl.Uniform2i(flgl.GetUniformLocation(pr, "u_size"), w, h);
    flgl.Uniform1f(flgl.GetUniformLocation(pr, "u_inv_spacing"), inv_spacing);
    st = fl_gl_quad_draw();
    return fl_gl_pass_end(2, fbo, st, "wrinkle");
}
