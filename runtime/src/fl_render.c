/* fl_render.c: the face's render passes as one list (fl_pass.h), run in order per draw,
 * each gated by its enabled flag, the quality level and the caller's skip mask, each timed
 * under its own fl_stats stage; plus the helpers every pass uses. */
#include "fl_pass.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const fl_pass_ops *const pass_list[] = {&fl_pass_surface, &fl_pass_shadow, &fl_pass_irradiance, &fl_pass_scatter, &fl_pass_final,
                                               &fl_pass_parts};
enum { PASS_COUNT = sizeof pass_list / sizeof pass_list[0] };

struct fl_render {
    fl_pass pass[PASS_COUNT];
    fl_frame base;              /* the fields set once at create */
    fl_render_options opt, built;   /* built: the sizes the targets were made for */
    int inited;
};

const fl_material fl_material_skin = {{1.0f, 1.0f, 1.0f}, {0.25f, 0.50f}, 0.25f, 0.25f, 0.028f, 1, {0, 0, 0, 0}};

void fl_render_default_options(fl_render_options *o)
{
    memset(o, 0, sizeof *o);
    o->quality = 3;
    o->exposure = 1.0f;
}

float fl_render_mm_per_unit(const fl_package *pkg)
{
    if (pkg->mm_per_unit > 0.0f) return pkg->mm_per_unit;   /* estimated at bake ('unit' meshes) */
    const char *u = pkg->units ? pkg->units : "unit";
    return !strcmp(u, "mm") ? 1.0f : !strcmp(u, "cm") ? 10.0f : !strcmp(u, "m") ? 1000.0f
         : !strcmp(u, "in") ? 25.4f : !strcmp(u, "dm") ? 100.0f : 1.0f;
}

static void resolve_sizes(const fl_frame *b, fl_render_options *o)
{
    if (o->shadow_size <= 0) o->shadow_size = 1024;
    if (o->texture_size <= 0) {
        int m = b->map_w > b->map_h ? b->map_w : b->map_h;
        o->texture_size = m < 256 ? 256 : m > 1024 ? 1024 : m;
    }
    if (!(o->exposure > 0.0f)) o->exposure = 1.0f;
}

fl_status fl_render_create(const fl_package *pkg, GLuint color_tex, fl_render **out)
{
    *out = NULL;
    fl_render *r = calloc(1, sizeof *r);
    if (!r) return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory (render passes)");
    fl_frame *b = &r->base;
    b->pkg = pkg;
    b->mm_per_unit = fl_render_mm_per_unit(pkg);
    fl_package_map_size(pkg, &b->map_w, &b->map_h);
    memcpy(b->bounds, pkg->lods[0].bounds, sizeof b->bounds);
    float grow = 0.0f;   /* the displaced face can leave lod 0's rest bounds */
    for (int i = 0; i < fl_package_map_count(pkg); i++) {
        fl_map_info mi;
        if (!fl_package_map_info(pkg, i, &mi) && mi.max_displacement > grow) grow = mi.max_displacement;
    }
    for (int k = 0; k < 3; k++) b->bounds[k] -= grow, b->bounds[k + 3] += grow;
    b->color_tex = color_tex;
    b->raster_scratch = fl_raster_scratch_new();   /* (NULL: each raster its own) */
    fl_render_default_options(&r->opt);
    resolve_sizes(b, &r->opt);
    r->built = r->opt;
    b->opt = &r->opt;
    fl_status st = FL_OK;
    for (int i = 0; i < PASS_COUNT && !st; i++) {
        fl_pass *p = &r->pass[i];
        p->ops = pass_list[i];
        p->enabled = 1;
        if (p->ops->state_size && !(p->state = calloc(1, p->ops->state_size)))
            st = fl_fail(FL_E_NOMEM, "fl_face_create: out of memory (pass %s)", p->ops->name);
        if (!st && p->ops->init) st = p->ops->init(p, b);
    }
    r->inited = 1;
    if (st) {
        fl_render_destroy(r);
        return st;
    }
    *out = r;
    return FL_OK;
}

void fl_render_destroy(fl_render *r)
{
    if (!r) return;
    for (int i = 0; i < PASS_COUNT; i++) {
        fl_pass *p = &r->pass[i];
        if (p->ops && p->ops->release && flgl.loaded) p->ops->release(p);
        free(p->state);
    }
    fl_raster_scratch_free(&r->base.raster_scratch);
    free(r);
}

fl_status fl_render_set_options(fl_render *r, const fl_render_options *o)
{
    if (!r || !o) return fl_fail(FL_E_ARGUMENT, "fl_face_set_render: NULL argument");
    if (o->quality < 0 || o->quality > 3) return fl_fail(FL_E_ARGUMENT, "fl_face_set_render: quality %d outside 0..3", o->quality);
    if ((int)o->debug < FL_DEBUG_NONE || o->debug > FL_DEBUG_NORMALS)
        return fl_fail(FL_E_ARGUMENT, "fl_face_set_render: unknown debug view %d", (int)o->debug);
    if (o->shadow_size < 0 || o->shadow_size > 8192 || o->texture_size < 0 || o->texture_size > 8192)
        return fl_fail(FL_E_ARGUMENT, "fl_face_set_render: shadow_size/texture_size outside 0..8192");
    if (!isfinite(o->exposure) || o->exposure < 0.0f) return fl_fail(FL_E_ARGUMENT, "fl_face_set_render: bad exposure");
    r->opt = *o;
    resolve_sizes(&r->base, &r->opt);
    return FL_OK;
}

fl_status fl_render_draw(fl_render *r, fl_frame *fr, fl_stats_acc *stats)
{
    /* the face's per-draw fields come in fr; the rest from create */
    fl_frame f = r->base;
    f.view = fr->view, f.vao = fr->vao, f.map_tex = fr->map_tex, f.index_count = fr->index_count;
    f.vertex_count = fr->vertex_count, f.lod = fr->lod, f.cpu_displaced = fr->cpu_displaced;
    f.verts_tex = fr->verts_tex, f.ring_tex = fr->ring_tex, f.chart_tex = fr->chart_tex;
    f.displaced_vbo = fr->displaced_vbo, f.ibo = fr->ibo, f.indices = fr->indices, f.displaced_px = fr->displaced_px, f.displaced_nrm = fr->displaced_nrm, f.pool = fr->pool;
    f.displaced_gen = fr->displaced_gen;
    f.map_px = fr->map_px, f.chart_px = fr->chart_px, f.texel_spacing = fr->texel_spacing;
    f.material = fr->material ? fr->material : &fl_material_skin;
    f.part_matrices = fr->part_matrices, f.part_count = fr->part_count, f.eye_turn = fr->eye_turn;
    f.ranges = fr->ranges, f.range_count = fr->range_count, f.first_index = 0;
    f.opt = &r->opt;
    flgl.GetIntegerv(GL_DRAW_FRAMEBUFFER_BINDING, &f.target_fbo);
    flgl.GetIntegerv(GL_VIEWPORT, f.viewport);
    fl_status st = FL_OK;
    int resized = r->opt.shadow_size != r->built.shadow_size || r->opt.texture_size != r->built.texture_size;
    for (int i = 0; i < PASS_COUNT && !st; i++) {
        fl_pass *p = &r->pass[i];
        if (resized && p->ops->resize) st = p->ops->resize(p, &f);
        if (st || !p->enabled || r->opt.quality < p->ops->min_quality || (r->opt.skip & (1u << p->ops->stage))) continue;
        fl_stats_begin(stats, p->ops->stage, 1);
        st = p->ops->run(p, &f);
        fl_stats_end(stats);
    }
    if (resized) r->built = r->opt;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, (GLuint)f.target_fbo);
    flgl.Viewport(f.viewport[0], f.viewport[1], f.viewport[2], f.viewport[3]);
    *fr = f;
    return st;
}

size_t fl_render_gpu_bytes(const fl_render *r, int *textures)
{
    size_t b = 0;
    int t = 0;
    for (int i = 0; r && i < PASS_COUNT; i++) b += r->pass[i].gpu_bytes, t += r->pass[i].textures;
    if (textures) *textures = t;
    return b;
}

size_t fl_render_cpu_bytes(const fl_render *r)
{
    size_t b = 0;
    for (int i = 0; r && i < PASS_COUNT; i++) b += r->pass[i].cpu_bytes;
    return b + (r ? fl_raster_scratch_bytes(r->base.raster_scratch) : 0);
}

/* ---- helpers ---------------------------------------------------------------------------- */
fl_status fl_pass_texture(fl_pass *p, GLenum ifmt, int w, int h, int linear, GLuint *out)
{
    GLenum fmt = ifmt == GL_RG32F || ifmt == GL_RG16F ? GL_RG : ifmt == GL_R32F ? GL_RED : GL_RGBA;
    fl_status st = fl_gl_texture_2d(ifmt, w, h, fmt, GL_FLOAT, NULL, linear, out);
    if (!st) p->gpu_bytes += (size_t)w * (size_t)h * fl_gl_format_bytes(ifmt), p->textures++;
    return st;
}

void fl_pass_texture_free(fl_pass *p, GLenum ifmt, int w, int h, GLuint *tex)
{
    if (!*tex) return;
    flgl.DeleteTextures(1, tex);
    p->gpu_bytes -= (size_t)w * (size_t)h * fl_gl_format_bytes(ifmt), p->textures--;
    *tex = 0;
}

fl_status fl_pass_fbo(const GLuint *color, int n, int w, int h, GLuint *depth_rb, GLuint *out)
{
    GLuint f = 0;
    flgl.GenFramebuffers(1, &f);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, f);
    GLenum bufs[4];
    for (int i = 0; i < n; i++) {
        flgl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0 + (GLenum)i, GL_TEXTURE_2D, color[i], 0);
        bufs[i] = GL_COLOR_ATTACHMENT0 + (GLenum)i;
    }
    flgl.DrawBuffers(n, bufs);
    if (depth_rb) {
        flgl.GenRenderbuffers(1, depth_rb);
        flgl.BindRenderbuffer(GL_RENDERBUFFER, *depth_rb);
        flgl.RenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT24, w, h);
        flgl.BindRenderbuffer(GL_RENDERBUFFER, 0);
        flgl.FramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, *depth_rb);
    }
    GLenum s = flgl.CheckFramebufferStatus(GL_FRAMEBUFFER);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    if (s != GL_FRAMEBUFFER_COMPLETE) {
        flgl.DeleteFramebuffers(1, &f);
        if (depth_rb) flgl.DeleteRenderbuffers(1, depth_rb), *depth_rb = 0;
        return fl_fail(FL_E_GL, "GL: render pass framebuffer incomplete (0x%04x)", s);
    }
    *out = f;
    return fl_gl_check("render pass framebuffer");
}

void fl_pass_bind(GLuint prog, const char *name, int unit, GLuint tex)
{
    GLint loc = flgl.GetUniformLocation(prog, name);
    if (loc < 0) return;
    flgl.ActiveTexture(GL_TEXTURE0 + (GLenum)unit);
    flgl.BindTexture(GL_TEXTURE_2D, tex);
    flgl.Uniform1i(loc, unit);
    flgl.ActiveTexture(GL_TEXTURE0);
}

fl_status fl_pass_face_program(const fl_frame *fr, fl_gl_cached_program slot[2], const char *name, const char *frag,
                               const char *defines, GLuint *out)
{
    int c = fr->cpu_displaced ? 1 : 0;
    fl_status st = fl_gl_cached_variant(&slot[c], name, c ? "shade.vert" : "displace.vert", frag, defines);
    *out = st ? 0 : slot[c].id;
    return st;
}

fl_status fl_pass_program_variant(fl_pass_variants *v, int key, const char *name, const char *vert, const char *frag,
                                  const char *defines, GLuint *out)
{
    int i = 0;
    *out = 0;
    if (strlen(defines) >= sizeof v->defines[0]) return fl_fail(FL_E_GL, "GL: %s: defines too long", name);
    while (i < FL_PASS_VARIANTS && !(v->prog[i].id && v->cpu[i] == key && !strcmp(v->defines[i], defines))) i++;
    if (i == FL_PASS_VARIANTS) {   /* a new state: replace the oldest */
        i = v->next, v->next = (v->next + 1) % FL_PASS_VARIANTS;
        if (v->prog[i].id && v->prog[i].epoch == fl_gl_epoch) flgl.DeleteProgram(v->prog[i].id);
        v->prog[i].id = 0;
        v->cpu[i] = key;
        strcpy(v->defines[i], defines);
    }
    fl_status st = fl_gl_cached_variant(&v->prog[i], name, vert, frag, defines);
    if (st) v->prog[i].id = 0;
    else *out = v->prog[i].id;
    return st;
}

fl_status fl_pass_face_variant(const fl_frame *fr, fl_pass_variants *v, const char *name, const char *frag,
                               const char *defines, GLuint *out)
{
    int c = fr->cpu_displaced ? 1 : 0;
    return fl_pass_program_variant(v, c, name, c ? "shade.vert" : "displace.vert", frag, defines, out);
}

void fl_pass_state_defines(const fl_frame *fr, const char *head, char *buf, size_t size)
{
    snprintf(buf, size, "%s\nFL_SHADOW_ON %d\nFL_SURFACE_FLAGS %u", head, fr->shadow_tex ? 1 : 0, fr->surface_flags);
}

fl_status fl_pass_draw_face(const fl_frame *fr, GLuint prog, const float mvp[16])
{
    flgl.UseProgram(prog);
    if (!fr->cpu_displaced) {
        fl_pass_bind(prog, "u_map", 15, fr->map_tex);
        fl_pass_bind(prog, "u_verts", 14, fr->verts_tex);
        fl_pass_bind(prog, "u_ring", 13, fr->ring_tex);
        flgl.Uniform2i(flgl.GetUniformLocation(prog, "u_size"), fr->map_w, fr->map_h);
        fl_displace_gl_eye_turn(prog, fr->eye_turn);
    }
    flgl.UniformMatrix4fv(flgl.GetUniformLocation(prog, "u_mvp"), 1, GL_FALSE, mvp);
    flgl.BindVertexArray(fr->vao);
    flgl.DrawElements(GL_TRIANGLES, (GLsizei)fr->index_count, GL_UNSIGNED_INT,
                      (const void *)((size_t)fr->first_index * sizeof(uint32_t)));
    flgl.BindVertexArray(0);
    for (GLenum u = GL_TEXTURE13; u <= GL_TEXTURE15; u++) {
        flgl.ActiveTexture(u);
        flgl.BindTexture(GL_TEXTURE_2D, 0);
    }
    flgl.ActiveTexture(GL_TEXTURE0);
    return fl_gl_check("draw face");
}

/* ---- lights (lights.glsl) and shadow lookup (shadow.glsl) ------------------------------- */
static void norm3(float v[3])
{
    float l = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (l > 0) v[0] /= l, v[1] /= l, v[2] /= l;
}

void fl_pass_up(const fl_frame *fr, float up[3])
{
    const char *s = fr->pkg ? fr->pkg->up : "+Y";
    up[0] = up[1] = up[2] = 0.0f;
    int i = s && strlen(s) == 2 ? (s[1] == 'X' ? 0 : s[1] == 'Y' ? 1 : 2) : 1;
    up[i] = s && s[0] == '-' ? -1.0f : 1.0f;
}

void fl_pass_light_values(const fl_frame *fr, fl_lights *o)
{
    const fl_view *v = fr->view;
    float *up = o->up, c[3], cam[3], key[3];
    fl_pass_up(fr, up);
    for (int i = 0; i < 3; i++) c[i] = 0.5f * (fr->bounds[i] + fr->bounds[i + 3]), cam[i] = v->eye[i] - c[i], key[i] = v->light[i];
    norm3(cam), norm3(key);
    /* fill: the key mirrored across the camera's vertical plane, lower; rim: behind, above */
    float kc = key[0] * cam[0] + key[1] * cam[1] + key[2] * cam[2], ku = key[0] * up[0] + key[1] * up[1] + key[2] * up[2];
    float fill[3], rim[3];
    for (int i = 0; i < 3; i++) {
        float side = key[i] - kc * cam[i] - ku * up[i];
        fill[i] = cam[i] * 0.8f - side + 0.1f * up[i];
        rim[i] = -cam[i] + 0.9f * up[i] - 0.6f * side;
    }
    norm3(fill), norm3(rim);
    const float dir[9] = {key[0], key[1], key[2], fill[0], fill[1], fill[2], rim[0], rim[1], rim[2]};
    const float rgb[9] = {1.6f, 1.52f, 1.4f, 0.32f, 0.36f, 0.44f, 0.9f, 0.9f, 1.0f};
    const float sky[3] = {0.18f, 0.19f, 0.22f}, ground[3] = {0.07f, 0.06f, 0.05f};
    memcpy(o->dir, dir, sizeof dir), memcpy(o->rgb, rgb, sizeof rgb);
    memcpy(o->sky, sky, sizeof sky), memcpy(o->ground, ground, sizeof ground);
}

void fl_pass_lights(GLuint prog, const fl_frame *fr)
{
    fl_lights l;
    fl_pass_light_values(fr, &l);
    for (int i = 0; i < 3; i++) {
        char name[32];
        snprintf(name, sizeof name, "u_light_dir[%d]", i);
        flgl.Uniform3f(flgl.GetUniformLocation(prog, name), l.dir[3 * i], l.dir[3 * i + 1], l.dir[3 * i + 2]);
        snprintf(name, sizeof name, "u_light_rgb[%d]", i);
        flgl.Uniform3f(flgl.GetUniformLocation(prog, name), l.rgb[3 * i], l.rgb[3 * i + 1], l.rgb[3 * i + 2]);
    }
    flgl.Uniform3f(flgl.GetUniformLocation(prog, "u_sky"), l.sky[0], l.sky[1], l.sky[2]);
    flgl.Uniform3f(flgl.GetUniformLocation(prog, "u_ground"), l.ground[0], l.ground[1], l.ground[2]);
    flgl.Uniform3f(flgl.GetUniformLocation(prog, "u_up"), l.up[0], l.up[1], l.up[2]);
    flgl.Uniform3f(flgl.GetUniformLocation(prog, "u_eye"), fr->view->eye[0], fr->view->eye[1], fr->view->eye[2]);
}

void fl_pass_shadow_uniforms(GLuint prog, const fl_frame *fr, int unit)
{
    flgl.Uniform1i(flgl.GetUniformLocation(prog, "u_shadow_on"), fr->shadow_tex ? 1 : 0);
    fl_pass_bind(prog, "u_shadow", unit, fr->shadow_tex);
    flgl.UniformMatrix4fv(flgl.GetUniformLocation(prog, "u_light_vp"), 1, GL_FALSE, fr->light_vp);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_vsm_min_var"), FL_VSM_MIN_VARIANCE);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_vsm_bleed"), FL_VSM_BLEED);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_vsm_bias"), FL_VSM_BIAS);
}

void fl_pass_unbind(int units)
{
    for (int i = units - 1; i >= 0; i--) {
        flgl.ActiveTexture(GL_TEXTURE0 + (GLenum)i);
        flgl.BindTexture(GL_TEXTURE_2D, 0);
    }
    flgl.UseProgram(0);
}

void fl_pass_covered_begin(void)
{
    flgl.Enable(GL_DEPTH_TEST);
    flgl.DepthFunc(GL_GREATER);
    flgl.DepthMask(GL_FALSE);
    flgl.DepthRange(1.0, 1.0);
}

void fl_pass_covered_end(void)
{
    flgl.DepthRange(0.0, 1.0);
    flgl.DepthMask(GL_TRUE);
    flgl.DepthFunc(GL_LESS);
    flgl.Disable(GL_DEPTH_TEST);
}

void fl_pass_surface_uniforms(GLuint prog, const fl_frame *fr, int unit)
{
    fl_pass_bind(prog, "u_normal_map", unit, fr->normal_tex);
    fl_pass_bind(prog, "u_wrinkle_compress", unit + 1, fr->wrinkle_compress_tex);
    fl_pass_bind(prog, "u_wrinkle_stretch", unit + 2, fr->wrinkle_stretch_tex);
    fl_pass_bind(prog, "u_wrinkle_s", unit + 3, fr->wrinkle_s_tex);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_wrinkle_gain"), fr->wrinkle_gain);
    flgl.Uniform1i(flgl.GetUniformLocation(prog, "u_surface_flags"), (GLint)fr->surface_flags);
    flgl.Uniform1i(flgl.GetUniformLocation(prog, "u_quality"), fr->opt->quality);
}
