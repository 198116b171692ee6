/* fl_pass_scatter.c: texture-space subsurface scattering (d'Eon & Luebke, GPU Gems 3 ch. 14).
 * The irradiance is blurred by the six-Gaussian skin profile as successive separable blurs
 * (variances add: each step blurs the previous result by the difference), and the weighted
 * sum Σ w_i · G(v_i) ∗ E is built on the way. Steps are in mm on the surface (the stretch
 * map) and stay inside a chart (scatter_blur.frag). fl_scatter_cpu is the CPU reference. */
#include "fl_pass.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* variances in mm², RGB weights (GPU Gems 3, ch. 14, table 14-1 / the issue) */
const float fl_skin_variance[6] = {0.0064f, 0.0484f, 0.187f, 0.567f, 1.99f, 7.41f};
const float fl_skin_weight[6][3] = {{0.233f, 0.455f, 0.649f}, {0.100f, 0.336f, 0.344f}, {0.118f, 0.198f, 0.0f},
                                    {0.113f, 0.007f, 0.007f}, {0.358f, 0.004f, 0.0f}, {0.078f, 0.0f, 0.0f}};
#define FL_SCATTER_TAPS 16   /* as in scatter_blur.frag */

/* One direction (dx, dy) of one Gaussian, exactly as scatter_blur.frag. */
static void blur_dir(int w, int h, const float *stretch, float var, int dx, int dy, const float *in, float *out)
{
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            const float *st = stretch + 4 * ((size_t)y * w + x);
            float *o = out + 4 * ((size_t)y * w + x);
            if (st[3] < 0.5f) { o[0] = o[1] = o[2] = o[3] = 0.0f; continue; }
            float mm = dx ? st[0] : st[1];
            float sigma = sqrtf(var) / (mm > 1e-6f ? mm : 1e-6f);
            sigma = sigma < 1e-3f ? 1e-3f : sigma > 64.0f ? 64.0f : sigma;
            int stride = (int)ceilf(3.0f * sigma / (float)FL_SCATTER_TAPS);
            int taps = (int)ceilf(3.5f * sigma / (float)stride);   /* out to 3.5 σ */
            if (taps > FL_SCATTER_TAPS) taps = FL_SCATTER_TAPS;
            float sum[3] = {0, 0, 0}, wsum = 0.0f;
            for (int k = -taps; k <= taps; k++) {
                int qx = x + k * stride * dx, qy = y + k * stride * dy;
                if (qx < 0 || qy < 0 || qx >= w || qy >= h) continue;
                const float *sq = stretch + 4 * ((size_t)qy * w + qx);
                if (sq[3] < 0.5f || sq[2] != st[2]) continue;
                float xx = (float)(k * stride), wt = expf(-0.5f * xx * xx / (sigma * sigma));
                const float *c = in + 4 * ((size_t)qy * w + qx);
                for (int i = 0; i < 3; i++) sum[i] += wt * c[i];
                wsum += wt;
            }
            for (int i = 0; i < 3; i++) o[i] = sum[i] / wsum;
            o[3] = 1.0f;
        }
}

void fl_scatter_blur_cpu(int w, int h, const float *stretch, float var, const float *in, float *tmp, float *out)
{
    blur_dir(w, h, stretch, var, 1, 0, in, tmp);
    blur_dir(w, h, stretch, var, 0, 1, tmp, out);
}

void fl_scatter_cpu(int w, int h, const float *stretch, const float *in, float *out)
{
    size_t n = (size_t)w * (size_t)h * 4;
    float *a = malloc(n * sizeof(float)), *b = malloc(n * sizeof(float)), *t = malloc(n * sizeof(float));
    if (!a || !b || !t) { free(a), free(b), free(t); memset(out, 0, n * sizeof(float)); return; }
    memset(out, 0, n * sizeof(float));
    const float *prev = in;
    float done = 0.0f;
    for (int i = 0; i < 6; i++) {
        float *g = i % 2 ? b : a;
        fl_scatter_blur_cpu(w, h, stretch, fl_skin_variance[i] - done, prev, t, g);
        done = fl_skin_variance[i];
        for (size_t k = 0; k < n; k += 4) {
            if (stretch[k + 3] < 0.5f) continue;
            for (int c = 0; c < 3; c++) out[k + c] += fl_skin_weight[i][c] * g[k + c];
            out[k + 3] = 1.0f;
        }
        prev = g;
    }
    free(a), free(b), free(t);
}

/* ---- GL pass ---------------------------------------------------------------------------- */
typedef struct scatter_state {
    int size;
    GLuint tmp, g[2], acc[2];            /* tmp: after the horizontal step; g: each Gaussian; acc: the sum */
    GLuint fbo_tmp, fbo_v[2];            /* fbo_v[i]: g[i] + acc[i] */
    GLuint coverage, attached;           /* the surface's depth mask (0: none), the one on the FBOs */
    fl_gl_cached_program prog;
} scatter_state;

static void release(fl_pass *p)
{
    scatter_state *s = p->state;
    GLuint f[3] = {s->fbo_tmp, s->fbo_v[0], s->fbo_v[1]};
    flgl.DeleteFramebuffers(3, f);
    s->fbo_tmp = s->fbo_v[0] = s->fbo_v[1] = 0;
    s->attached = 0;
    fl_pass_texture_free(p, GL_RGBA32F, s->size, s->size, &s->tmp);
    for (int i = 0; i < 2; i++) {
        fl_pass_texture_free(p, GL_RGBA32F, s->size, s->size, &s->g[i]);
        fl_pass_texture_free(p, GL_RGBA32F, s->size, s->size, &s->acc[i]);
    }
}

static fl_status build(fl_pass *p, int size)
{
    scatter_state *s = p->state;
    release(p);
    s->size = size;
    fl_status st = fl_pass_texture(p, GL_RGBA32F, size, size, 0, &s->tmp);
    for (int i = 0; i < 2 && !st; i++) {
        st = fl_pass_texture(p, GL_RGBA32F, size, size, 0, &s->g[i]);
        if (!st) st = fl_pass_texture(p, GL_RGBA32F, size, size, 1, &s->acc[i]);
        GLuint t[2] = {s->g[i], s->acc[i]};
        if (!st) st = fl_pass_fbo(t, 2, size, size, NULL, &s->fbo_v[i]);
    }
    if (!st) st = fl_pass_fbo(&s->tmp, 1, size, size, NULL, &s->fbo_tmp);
    /* cleared once: the blur writes covered texels only, and its taps read A = 0 as off the surface */
    GLuint f[3] = {s->fbo_tmp, s->fbo_v[0], s->fbo_v[1]};
    for (int i = 0; i < 3 && !st; i++) {
        flgl.BindFramebuffer(GL_FRAMEBUFFER, f[i]);
        flgl.ClearColor(0.0f, 0.0f, 0.0f, 0.0f);
        flgl.Clear(GL_COLOR_BUFFER_BIT);
    }
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    return st ? st : fl_gl_check("scatter targets");
}

fl_status fl_scatter_gl(fl_pass *p, GLuint irradiance, GLuint stretch, int size, GLuint *out)
{
    scatter_state *s = p->state;
    fl_status st = FL_OK;
    if (!s->tmp || s->size != size) st = build(p, size);
    if (!st) st = fl_gl_cached(&s->prog, "scatter blur", "quad.vert", "scatter_blur.frag");
    if (st) return st;
    GLuint pr = s->prog.id;
    if (s->attached != s->coverage) {   /* the blur runs on covered texels only: llvmpipe skips the rest early */
        GLuint f[3] = {s->fbo_tmp, s->fbo_v[0], s->fbo_v[1]};
        for (int i = 0; i < 3; i++) {
            flgl.BindFramebuffer(GL_FRAMEBUFFER, f[i]);
            flgl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, s->coverage, 0);
        }
        s->attached = s->coverage;
    }
    flgl.UseProgram(pr);
    flgl.Viewport(0, 0, size, size);
    if (s->coverage) fl_pass_covered_begin();   /* the surface's texels only */
    else flgl.Disable(GL_DEPTH_TEST);
    fl_pass_bind(pr, "u_stretch", 1, stretch);
    GLuint prev = irradiance;
    float done = 0.0f;
    for (int i = 0; i < 6 && !st; i++) {
        flgl.Uniform1f(flgl.GetUniformLocation(pr, "u_var"), fl_skin_variance[i] - done);
        done = fl_skin_variance[i];
        /* horizontal: prev → tmp */
        flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo_tmp);
        fl_pass_bind(pr, "u_src", 0, prev);
        fl_pass_bind(pr, "u_acc", 2, 0);
        flgl.Uniform2i(flgl.GetUniformLocation(pr, "u_dir"), 1, 0);
        flgl.Uniform1i(flgl.GetUniformLocation(pr, "u_accumulate"), 0);
        st = fl_gl_quad_draw();
        /* vertical: tmp → g[i%2], and acc[i%2] = acc[(i+1)%2] + w_i · g */
        int c = i % 2;
        flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo_v[c]);
        fl_pass_bind(pr, "u_src", 0, s->tmp);
        fl_pass_bind(pr, "u_acc", 2, s->acc[1 - c]);
        flgl.Uniform2i(flgl.GetUniformLocation(pr, "u_dir"), 0, 1);
        flgl.Uniform1i(flgl.GetUniformLocation(pr, "u_accumulate"), i == 0 ? 2 : 1);
        flgl.Uniform3f(flgl.GetUniformLocation(pr, "u_weight"), fl_skin_weight[i][0], fl_skin_weight[i][1], fl_skin_weight[i][2]);
        if (!st) st = fl_gl_quad_draw();
        prev = s->g[c];
    }
    fl_pass_unbind(3);
    fl_pass_covered_end();
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    if (!st) *out = s->acc[1];   /* step 5 wrote acc[1] */
    return st ? st : fl_gl_check("scatter pass");
}

static fl_status scatter_run(fl_pass *p, fl_frame *fr)
{
    if (!fr->irradiance_tex) return FL_OK;   /* the irradiance pass was skipped */
    ((scatter_state *)p->state)->coverage = fr->coverage_depth;
    return fl_scatter_gl(p, fr->irradiance_tex, fr->stretch_tex, fr->tex_w, &fr->scatter_tex);
}

const fl_pass_ops fl_pass_scatter = {
    .name = "scatter", .stage = FL_STAGE_BLUR, .min_quality = 3, .state_size = sizeof(scatter_state),
    .run = scatter_run, .release = release,
};
