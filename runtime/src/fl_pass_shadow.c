/* fl_pass_shadow.c: variance shadow map (Donnelly & Lauritzen) from the key light. The
 * displaced face is drawn with an orthographic projection along the light, fitted to its
 * bounds, into RG32F moments (depth, depth²); a separable Gaussian blurs them; shadow.glsl
 * reads them with the Chebyshev bound and light-bleeding reduction (fl_vsm_visibility here
 * is the CPU reference). The face shadows itself: nose on cheek, brow on eyelid; the parts
 * (eyes, teeth, tongue, mouth cavity) are drawn into it too, so the mouth's roof and lips
 * darken the teeth and tongue inside. */
#include "fl_pass.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

typedef struct shadow_state {
    int size;
    GLuint moments, tmp, depth_rb, fbo_draw, fbo_tmp, fbo_back;
    fl_gl_cached_program depth[2], blur, part_depth;
    int blur_size;   /* the map size the blur program's taps were built for */
} shadow_state;

float fl_vsm_visibility(float m1, float m2, float t, float min_variance, float bleed)
{
    t -= FL_VSM_BIAS;   /* as shadow.glsl */
    if (t <= m1) return 1.0f;
    float var = m2 - m1 * m1;
    if (var < min_variance) var = min_variance;
    float d = t - m1, p = var / (var + d * d);
    p = (p - bleed) / (1.0f - bleed);
    return p < 0.0f ? 0.0f : p > 1.0f ? 1.0f : p;
}

/* Blur width: about 1/400 of the map per sigma, whatever its resolution. */
static float blur_sigma(int size) { return (float)size / 400.0f; }
#define FL_VSM_MAX_RADIUS 63   /* taps each side (sigma 20 texels: an 8192² map needs 52) */

/* The texels the face can cover in the light's view: the light-space box of the corners of its
 * bounds (lod 0 grown by the largest displacement), grown by `margin` texels, clipped to the map
 * (x0, y0, x1, y1 inclusive). The blur runs there only: no lookup reads outside it. */
static void footprint(const fl_frame *fr, int size, int margin, int box[4])
{
    float lo[2] = {1e30f, 1e30f}, hi[2] = {-1e30f, -1e30f};
    for (int c = 0; c < 8; c++) {
        float p[3] = {fr->bounds[(c & 1) ? 3 : 0], fr->bounds[(c & 2) ? 4 : 1], fr->bounds[(c & 4) ? 5 : 2]};
        for (int a = 0; a < 2; a++) {
            float v = fr->light_vp[a] * p[0] + fr->light_vp[4 + a] * p[1] + fr->light_vp[8 + a] * p[2] + fr->light_vp[12 + a];
            if (v < lo[a]) lo[a] = v;
            if (v > hi[a]) hi[a] = v;
        }
    }
    for (int a = 0; a < 2; a++) {
        int l = (int)floorf((lo[a] * 0.5f + 0.5f) * (float)size) - margin, h = (int)ceilf((hi[a] * 0.5f + 0.5f) * (float)size) + margin;
        box[a] = l < 0 ? 0 : l;
        box[a + 2] = h > size - 1 ? size - 1 : h;
    }
}

static void release(fl_pass *p)
{
    shadow_state *s = p->state;
    GLuint f[3] = {s->fbo_draw, s->fbo_tmp, s->fbo_back};
    flgl.DeleteFramebuffers(3, f);
    if (s->depth_rb) flgl.DeleteRenderbuffers(1, &s->depth_rb);
    fl_pass_texture_free(p, GL_RG32F, s->size, s->size, &s->moments);
    fl_pass_texture_free(p, GL_RG32F, s->size, s->size, &s->tmp);
    s->fbo_draw = s->fbo_tmp = s->fbo_back = s->depth_rb = 0;
}

static fl_status build(fl_pass *p, fl_frame *fr)
{
    shadow_state *s = p->state;
    release(p);
    s->size = fr->opt->shadow_size;
    fl_status st = fl_pass_texture(p, GL_RG32F, s->size, s->size, 1, &s->moments);
    if (!st) st = fl_pass_texture(p, GL_RG32F, s->size, s->size, 0, &s->tmp);
    if (!st) st = fl_pass_fbo(&s->moments, 1, s->size, s->size, &s->depth_rb, &s->fbo_draw);
    if (!st) st = fl_pass_fbo(&s->tmp, 1, s->size, s->size, NULL, &s->fbo_tmp);
    if (!st) st = fl_pass_fbo(&s->moments, 1, s->size, s->size, NULL, &s->fbo_back);
    if (!st) p->gpu_bytes += (size_t)s->size * (size_t)s->size * 4;   /* the depth renderbuffer */
    return st;
}

static fl_status resize(fl_pass *p, fl_frame *fr)
{
    shadow_state *s = p->state;
    if (s->size == fr->opt->shadow_size) return FL_OK;
    if (s->depth_rb) p->gpu_bytes -= (size_t)s->size * (size_t)s->size * 4;
    return build(p, fr);
}

/* Orthographic light projection: x, y across the light, z along it, the bounds' sphere → [−1, 1]. */
void fl_shadow_light_matrix(const float bounds[6], const float light[3], const float up_hint[3], float out[16])
{
    float c[3], r = 0.0f, l[3] = {light[0], light[1], light[2]};
    for (int i = 0; i < 3; i++) {
        c[i] = 0.5f * (bounds[i] + bounds[i + 3]);
        float e = 0.5f * (bounds[i + 3] - bounds[i]);
        r += e * e;
    }
    r = sqrtf(r) * 1.02f;
    float ll = sqrtf(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
    for (int i = 0; i < 3; i++) l[i] /= ll;
    float u[3] = {up_hint[0], up_hint[1], up_hint[2]};
    if (fabsf(u[0] * l[0] + u[1] * l[1] + u[2] * l[2]) > 0.95f) u[0] = l[1], u[1] = l[2], u[2] = l[0];
    float x[3] = {u[1] * l[2] - u[2] * l[1], u[2] * l[0] - u[0] * l[2], u[0] * l[1] - u[1] * l[0]};
    float xl = sqrtf(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (int i = 0; i < 3; i++) x[i] /= xl;
    float y[3] = {l[1] * x[2] - l[2] * x[1], l[2] * x[0] - l[0] * x[2], l[0] * x[1] - l[1] * x[0]};
    /* depth grows away from the light: z = −l·(p − c) / r */
    const float *rows[3] = {x, y, l};
    float sgn[3] = {1.0f, 1.0f, -1.0f};
    memset(out, 0, 16 * sizeof(float));
    for (int row = 0; row < 3; row++) {
        float d = 0.0f;
        for (int k = 0; k < 3; k++) out[k * 4 + row] = sgn[row] * rows[row][k] / r, d += rows[row][k] * c[k];
        out[12 + row] = -sgn[row] * d / r;
    }
    out[15] = 1.0f;
}

/* The blur's program for this map size: radius and tap weights compiled in (a constant loop
 * llvmpipe unrolls; weights printed exactly, %.9e), rebuilt when the size changes. */
static fl_status blur_program(shadow_state *s, int *radius)
{
    float sigma = blur_sigma(s->size), w[FL_VSM_MAX_RADIUS + 1], wsum = 0.0f;
    int r = (int)ceilf(2.5f * sigma);
    if (r > FL_VSM_MAX_RADIUS) r = FL_VSM_MAX_RADIUS;
    *radius = r;
    if (s->blur.id && s->blur.epoch == fl_gl_epoch && s->blur_size == s->size) return FL_OK;
    if (s->blur.id && s->blur.epoch == fl_gl_epoch) flgl.DeleteProgram(s->blur.id);
    s->blur.id = 0;
    for (int k = 0; k <= r; k++) w[k] = expf(-0.5f * (float)(k * k) / (sigma * sigma)), wsum += (k ? 2.0f : 1.0f) * w[k];
    /* each tap: ", " and "%.9e" (at most 15 characters for a weight in (0, 1]) */
    char defines[48 + 18 * (FL_VSM_MAX_RADIUS + 1)];
    size_t n = (size_t)snprintf(defines, sizeof defines, "FL_VSM_RADIUS %d\nFL_VSM_WEIGHTS ", r);
    for (int k = 0; k <= r && n < sizeof defines; k++)
        n += (size_t)snprintf(defines + n, sizeof defines - n, "%s%.9e", k ? ", " : "", w[k] / wsum);
    if (n >= sizeof defines) return fl_fail(FL_E_GL, "vsm blur: %d taps do not fit the shader's defines", r + 1);
    fl_status st = fl_gl_cached_variant(&s->blur, "vsm blur", "quad.vert", "vsm_blur.frag", defines);
    if (!st) s->blur_size = s->size;
    return st;
}

static fl_status shadow_run(fl_pass *p, fl_frame *fr)
{
    shadow_state *s = p->state;
    if (!s->moments || s->size != fr->opt->shadow_size) {
        fl_status st = build(p, fr);
        if (st) return st;
    }
    float up[3];
    fl_pass_up(fr, up);
    fl_shadow_light_matrix(fr->bounds, fr->view->light, up, fr->light_vp);
    GLuint prog = 0;
    fl_status st = fl_pass_face_program(fr, s->depth, "vsm depth", "vsm_depth.frag", NULL, &prog);

    if (!st && fr->parts) st = fl_gl_cached(&s->part_depth, "vsm depth (parts)", "parts.vert", "vsm_depth.frag");
    if (st) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo_draw);
    flgl.Viewport(0, 0, s->size, s->size);
    flgl.ClearColor(1.0f, 1.0f, 0.0f, 0.0f);   /* nothing in the way: depth 1 */
    flgl.ClearDepth(1.0);
    flgl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    flgl.Enable(GL_DEPTH_TEST);
    flgl.DepthFunc(GL_LESS);
    st = fl_pass_draw_face(fr, prog, fr->light_vp);
    if (!st && fr->parts) {
        flgl.UseProgram(s->part_depth.id);
        flgl.UniformMatrix4fv(flgl.GetUniformLocation(s->part_depth.id, "u_mvp"), 1, GL_FALSE, fr->light_vp);
        st = fl_pass_parts_draw(fr, s->part_depth.id);
    }
    flgl.Disable(GL_DEPTH_TEST);
    int radius = 0;
    if (!st) st = blur_program(s, &radius);
    /* Lookups land within a texel of the face's footprint (bilinear): the vertical pass blurs that
     * (+ 2 texels), the horizontal one that grown by the vertical radius; the rest keeps the
     * cleared moments (nothing in the way), which no lookup reads. */
    int box[2][4];
    footprint(fr, s->size, 2 + radius, box[0]);
    footprint(fr, s->size, 2, box[1]);
    box[0][0] = box[1][0], box[0][2] = box[1][2];   /* pass 0 runs along x: only its rows grow */
    const GLuint fbo[2] = {s->fbo_tmp, s->fbo_back}, src[2] = {s->moments, s->tmp};
    flgl.Enable(GL_SCISSOR_TEST);
    for (int pass = 0; pass < 2 && !st; pass++) {
        flgl.BindFramebuffer(GL_FRAMEBUFFER, fbo[pass]);
        flgl.Scissor(box[pass][0], box[pass][1], box[pass][2] - box[pass][0] + 1, box[pass][3] - box[pass][1] + 1);
        flgl.UseProgram(s->blur.id);
        fl_pass_bind(s->blur.id, "u_src", 0, src[pass]);
        flgl.Uniform2i(flgl.GetUniformLocation(s->blur.id, "u_dir"), pass == 0, pass == 1);
        st = fl_gl_quad_draw();
    }
    flgl.Disable(GL_SCISSOR_TEST);
    fl_pass_unbind(1);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    if (!st) fr->shadow_tex = s->moments;
    return st ? st : fl_gl_check("shadow pass");
}

static fl_status shadow_init(fl_pass *p, fl_frame *fr)
{
    (void)p, (void)fr;   /* targets are made at the first run, at the size then asked for */
    return FL_OK;
}

const fl_pass_ops fl_pass_shadow = {
    .name = "shadow", .stage = FL_STAGE_SHADOW, .min_quality = 2, .state_size = sizeof(shadow_state),
    .init = shadow_init, .resize = resize, .run = shadow_run, .release = release,
};
