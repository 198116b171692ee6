/* fl_pass_surface.c: the shading normal's inputs (skin_surface.glsl), quality ≥ 1. Uploads
 * the package's tangent-space normal map (TEXCOORD_0) and wrinkle maps (deformation UV) once,
 * and per draw computes the wrinkle factor s of the final map (stage 5, fl_wrinkle.c: the GL
 * pass, or its CPU reference on the CPU path, kept there while the map is: fr->displaced_gen)
 * when wrinkle maps blend with it or the debug view shows it; publishes them in fl_frame for
 * the composition and the irradiance pass. */
#include "fl_pass.h"

#include <stdlib.h>
#include <string.h>

#define FL_WRINKLE_GAIN 8.0f   /* blend = clamp(gain·s): 12.5% compression shows the full wrinkle map */

typedef struct surface_state {
    GLuint normal_tex, compress_tex, stretch_tex, s_tex[2];
    int s_cur;                  /* the s texture written last */
    float *s_cpu;               /* CPU path: s before upload (into the other s texture than last frame's, which the
                                 * GL may still be reading: a write into it would wait for that frame) */
    unsigned s_gen;             /* CPU path: the final map's fr->displaced_gen that s_tex[s_cur] was made from */
} surface_state;

static fl_status upload(fl_pass *p, const fl_package *pkg, const char *which, GLuint *out)
{
    int w = 0, h = 0;
    const uint8_t *rgba = NULL;
    *out = 0;
    if (fl_package_texture(pkg, which, &w, &h, &rgba) || !rgba) return FL_OK;   /* the package has none */
    fl_status st = fl_gl_texture_rgba8_mipmapped(w, h, rgba, which, out);
    if (!st) p->gpu_bytes += (size_t)w * (size_t)h * 4 * 4 / 3, p->textures++;   /* with mip levels */
    return st;
}

static fl_status init(fl_pass *p, fl_frame *fr)
{
    surface_state *s = p->state;
    fl_status st = upload(p, fr->pkg, "normal", &s->normal_tex);
    if (!st) st = upload(p, fr->pkg, "wrinkle_compress", &s->compress_tex);
    if (!st) st = upload(p, fr->pkg, "wrinkle_stretch", &s->stretch_tex);
    if (!st) st = fl_pass_texture(p, GL_R32F, fr->map_w, fr->map_h, 1, &s->s_tex[0]);
    return st;
}

static fl_status run(fl_pass *p, fl_frame *fr)
{
    surface_state *s = p->state;
    int wrinkles = s->compress_tex || s->stretch_tex;
    fl_status st = FL_OK;
    if (wrinkles || fr->opt->debug == FL_DEBUG_WRINKLES) {
        float inv = fr->texel_spacing > 0.0f ? 1.0f / fr->texel_spacing : 0.0f;
        int cpu = fr->map_px && fr->chart_px;
        int held = cpu && fr->displaced_gen && fr->displaced_gen == s->s_gen;   /* the map of the s uploaded last (a face at rest) */
        if (cpu && !held) {   /* the CPU path: the reference, uploaded for the draw */
            size_t n = (size_t)fr->map_w * (size_t)fr->map_h;
            if (!s->s_cpu && !(s->s_cpu = malloc(n * sizeof(float))))
                return fl_fail(FL_E_NOMEM, "surface pass: out of memory (wrinkle factor)");
            if (!s->s_tex[1] && (st = fl_pass_texture(p, GL_R32F, fr->map_w, fr->map_h, 1, &s->s_tex[1]))) return st;
            fl_wrinkle_cpu(fr->map_w, fr->map_h, fr->chart_px, fr->map_px, inv, s->s_cpu);
            s->s_cur ^= 1;
            flgl.BindTexture(GL_TEXTURE_2D, s->s_tex[s->s_cur]);
            flgl.TexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, fr->map_w, fr->map_h, GL_RED, GL_FLOAT, s->s_cpu);
            flgl.BindTexture(GL_TEXTURE_2D, 0);
            st = fl_gl_check("upload wrinkle factor");
            s->s_gen = st ? 0 : fr->displaced_gen;
        } else if (!cpu) {
            s->s_gen = 0;
            st = fl_wrinkle_gl(fr->map_w, fr->map_h, fr->chart_tex, fr->map_tex, inv, s->s_tex[s->s_cur]);
        }
        fr->wrinkle_s_tex = s->s_tex[s->s_cur];
        fr->wrinkle_s_px = cpu ? s->s_cpu : NULL;   /* (held: the s computed last) */
        fr->surface_flags |= 8u;
    }
    fr->normal_tex = s->normal_tex;
    fr->wrinkle_compress_tex = s->compress_tex, fr->wrinkle_stretch_tex = s->stretch_tex;
    fr->wrinkle_gain = FL_WRINKLE_GAIN;
    fr->surface_flags |= (s->normal_tex ? 1u : 0u) | (s->compress_tex ? 2u : 0u) | (s->stretch_tex ? 4u : 0u);
    return st;
}

static void release(fl_pass *p)
{
    surface_state *s = p->state;
    GLuint t[3] = {s->normal_tex, s->compress_tex, s->stretch_tex};
    flgl.DeleteTextures(3, t);
    flgl.DeleteTextures(2, s->s_tex);
    free(s->s_cpu);
    memset(s, 0, sizeof *s);
}

const fl_pass_ops fl_pass_surface = {
    .name = "surface", .stage = FL_STAGE_WRINKLES, .min_quality = 1, .state_size = sizeof(surface_state),
    .init = init, .resize = NULL, .run = run, .release = release,
};
