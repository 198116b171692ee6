/* fl_pass_irradiance.c: the face's irradiance in texture space (the deformation UV: one
 * layout without overlaps), the input of the skin-profile blur (fl_pass_scatter.c), and
 * the stretch map that makes that blur millimetres on the surface. Each vertex carries its
 * chart (the connected piece of the mesh it belongs to, split at UV seams) in attribute 13,
 * so the blur never mixes two charts that lie side by side in the atlas. */
#include "fl_pass.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct irr_state {
    int size;
    GLuint irr, stretch, depth, fbo;   /* depth (GL path; the CPU path's is fl_visible's): < 1 where a triangle covers the texel (fr->coverage_depth) */
    GLuint chart_vbo[FL_MAX_LODS];
    fl_pass_variants prog, vis_prog;
    fl_visible *visible;   /* the CPU path's texture-space visibility buffer (fl_pass_visible.c) */
    unsigned gen;          /* counts the irradiances drawn (fr->irradiance_gen) */
    /* the CPU path: what the irradiance was last drawn from (the same again is the same irradiance) */
    struct irr_inputs {
        unsigned epoch, shadow_gen, surface_flags, displaced_gen;
        GLuint irr, shadow_tex, color_tex, normal_tex, compress_tex, stretch_tex;
        int lod, size;
        uint32_t nv;
        fl_view view;
        fl_render_options opt;
        float light_vp[16], wrinkle_gain;
    } in;
    int kept, kept_c;      /* kept_c: the kept irradiance is the C's (irr_px holds it) */
    GLuint kept_coverage;  /* the coverage (fr->coverage_depth) it published */
    /* the CPU path under llvmpipe: the irradiance in C (fl_irradiance_cpu) over the covered texels */
    struct irr_static { unsigned epoch, flags; int lod, size; GLuint color, normal, compress, stretch; } c_from;
    fl_irr_texel *c_texels;
    int c_count, c_ready;
    GLuint c_coverage;
    float *irr_px;         /* irradiance then stretch, size² RGBA each (0 off the surface) */
} irr_state;

static uint32_t find(uint32_t *parent, uint32_t v)
{
    while (parent[v] != v) parent[v] = parent[parent[v]], v = parent[v];
    return v;
}

/* Chart id per vertex: connected components of the triangles (1..n). */
fl_status fl_chart_ids(uint32_t nv, const uint32_t *idx, uint32_t ni, float *ids)
{
    uint32_t *parent = malloc((size_t)nv * sizeof *parent), *label = calloc((size_t)nv, sizeof *label);
    if (!parent || !label) { free(parent), free(label); return fl_fail(FL_E_NOMEM, "irradiance pass: out of memory (charts)"); }
    for (uint32_t v = 0; v < nv; v++) parent[v] = v;
    for (uint32_t t = 0; t + 2 < ni; t += 3)
        for (int k = 1; k < 3; k++) {
            uint32_t a = find(parent, idx[t]), b = find(parent, idx[t + k]);
            if (a != b) parent[a < b ? b : a] = a < b ? a : b;
        }
    uint32_t n = 0;
    for (uint32_t v = 0; v < nv; v++) {
        uint32_t r = find(parent, v);
        if (!label[r]) label[r] = ++n;
        ids[v] = (float)label[r];
    }
    free(parent), free(label);
    return FL_OK;
}

static fl_status add_charts(fl_pass *p, const fl_frame *fr)
{
    irr_state *s = p->state;
    fl_mesh_view m;
    fl_status st = fl_package_lod(fr->pkg, fr->lod, &m);
    if (st) return st;
    float *ids = malloc((size_t)m.vertex_count * sizeof(float) + 4);
    if (!ids) return fl_fail(FL_E_NOMEM, "irradiance pass: out of memory (charts)");
    st = fl_chart_ids(m.vertex_count, m.indices, m.index_count, ids);
    if (!st) {
        flgl.BindVertexArray(fr->vao);
        flgl.GenBuffers(1, &s->chart_vbo[fr->lod]);
        flgl.BindBuffer(GL_ARRAY_BUFFER, s->chart_vbo[fr->lod]);
        flgl.BufferData(GL_ARRAY_BUFFER, (GLsizeiptr)(m.vertex_count * sizeof(float)), ids, GL_STATIC_DRAW);
        flgl.VertexAttribPointer(13, 1, GL_FLOAT, GL_FALSE, 0, (const void *)0);
        flgl.EnableVertexAttribArray(13);
        flgl.BindVertexArray(0);
        flgl.BindBuffer(GL_ARRAY_BUFFER, 0);
        p->gpu_bytes += m.vertex_count * sizeof(float);
        st = fl_gl_check("irradiance pass: chart ids");
    }
    free(ids);
    return st;
}

static void release_targets(fl_pass *p)
{
    irr_state *s = p->state;
    if (s->fbo) flgl.DeleteFramebuffers(1, &s->fbo), s->fbo = 0;
    fl_pass_texture_free(p, GL_RGBA32F, s->size, s->size, &s->irr);
    fl_pass_texture_free(p, GL_RGBA32F, s->size, s->size, &s->stretch);
    if (s->depth) flgl.DeleteTextures(1, &s->depth), s->depth = 0, p->gpu_bytes -= (size_t)s->size * (size_t)s->size * 4, p->textures--;
}

static void release_c(fl_pass *p)
{
    irr_state *s = p->state;
    if (s->irr_px) p->cpu_bytes -= (size_t)s->size * (size_t)s->size * 8 * sizeof(float);
    if (s->c_texels) p->cpu_bytes -= (size_t)s->c_count * sizeof *s->c_texels;
    free(s->irr_px), free(s->c_texels);
    s->irr_px = NULL, s->c_texels = NULL, s->c_count = s->c_ready = 0, s->kept_c = 0;
}

static void release(fl_pass *p)
{
    irr_state *s = p->state;
    release_c(p);
    release_targets(p);
    s->kept = 0;
    fl_visible_release(p, &s->visible);
    for (int i = 0; i < FL_MAX_LODS; i++)
        if (s->chart_vbo[i]) flgl.DeleteBuffers(1, &s->chart_vbo[i]), s->chart_vbo[i] = 0;
}

static fl_status build(fl_pass *p, const fl_frame *fr)
{
    irr_state *s = p->state;
    release_c(p);
    release_targets(p);
    s->size = fr->opt->texture_size;
    fl_status st = fl_pass_texture(p, GL_RGBA32F, s->size, s->size, 1, &s->irr);
    if (!st) st = fl_pass_texture(p, GL_RGBA32F, s->size, s->size, 0, &s->stretch);
    GLuint t[2] = {s->irr, s->stretch};
    int own_depth = !(fr->displaced_vbo && fr->ibo);   /* the CPU path's coverage is the visibility buffer's depth */
    if (!st && own_depth) st = fl_gl_texture_2d(GL_DEPTH_COMPONENT24, s->size, s->size, GL_DEPTH_COMPONENT, GL_UNSIGNED_INT, NULL, 0, &s->depth);
    if (!st && own_depth) p->gpu_bytes += (size_t)s->size * (size_t)s->size * 4, p->textures++;
    if (!st) st = fl_pass_fbo(t, 2, s->size, s->size, NULL, &s->fbo);
    if (st) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo);
    if (own_depth) flgl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, s->depth, 0);
    GLenum c = flgl.CheckFramebufferStatus(GL_FRAMEBUFFER);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    return c == GL_FRAMEBUFFER_COMPLETE ? fl_gl_check("irradiance pass targets")
                                        : fl_fail(FL_E_GL, "GL: irradiance framebuffer incomplete (0x%04x)", c);
}

/* the uniforms and textures (units 0–1 + FL_SURFACE_UNITS from `first`) of either program */
static void irr_uniforms(GLuint prog, fl_frame *fr, int first)
{
    fl_pass_bind(prog, "u_color", first, fr->color_tex);
    fl_pass_shadow_uniforms(prog, fr, first + 1);
    fl_pass_lights(prog, fr);
    fl_pass_surface_uniforms(prog, fr, first + 2);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_mm_per_unit"), fr->mm_per_unit);
}

/* The CPU path's irradiance is a function of the displaced vertices and the final map (the wrinkle
 * factor), both named by fr->displaced_gen, the view (the fill and rim lights follow the camera), the
 * light and its shadow map, the options and the face's textures: where none changed since the last
 * draw, the irradiance it holds is this one (a held face, a still camera and light). in: this
 * frame's, filled here. */
static int unchanged(const irr_state *s, const fl_frame *fr, struct irr_inputs *in)
{
    memset(in, 0, sizeof *in);   /* (memcmp'd whole: no stray padding) */
    in->epoch = fl_gl_epoch, in->shadow_gen = fr->shadow_gen, in->surface_flags = fr->surface_flags;
    in->irr = s->irr, in->shadow_tex = fr->shadow_tex, in->color_tex = fr->color_tex;
    in->normal_tex = fr->normal_tex, in->compress_tex = fr->wrinkle_compress_tex, in->stretch_tex = fr->wrinkle_stretch_tex;
    in->lod = fr->lod, in->size = s->size, in->nv = fr->vertex_count, in->view = *fr->view, in->opt = *fr->opt;
    memcpy(in->light_vp, fr->light_vp, sizeof in->light_vp), in->wrinkle_gain = fr->wrinkle_gain;
    in->displaced_gen = fr->displaced_gen;
    return s->kept && fr->displaced_gen && (!fr->shadow_tex || fr->shadow_gen) && !memcmp(&s->in, in, sizeof *in);
}

/* the irradiance just drawn is the one of `in` (0 generations: not known, drawn again next time) */
static void keep(irr_state *s, const fl_frame *fr, const struct irr_inputs *in)
{
    s->in = *in, s->kept_coverage = fr->coverage_depth, s->kept = 1;
}

/* ---- the CPU path's irradiance in C ---------------------------------------------------------
 * llvmpipe shades the 36.6k covered texels of ICT Medium (256²) in ~28 ms of process CPU, and the
 * scatter's read-back waits for it; fl_irradiance_cpu does the same arithmetic in a few ms and hands
 * its arrays to the scatter (no read-back). Its inputs must be on the CPU: the VSM moments blurred
 * in C (fr->shadow_px), the wrinkle factor (fr->wrinkle_s_px). Tests turn it off for the GL's. */
static int c_irradiance = 1;   /* 0: the GL's; 1: the C's; 2: the C's, then the GL's drawn too and compared (tests) */
static fl_irr_compare c_compared;
int fl_irradiance_set_cpu(int on) { int was = c_irradiance; c_irradiance = on; return was; }
fl_irr_compare fl_irradiance_compared(void) { return c_compared; }

static int c_possible(const fl_frame *fr, const fl_mesh_view *m)
{
    return c_irradiance && fl_pass_cpu_blurs() && fr->indices && (!fr->shadow_tex || fr->shadow_px) &&
           (!(fr->surface_flags & 8u) || fr->wrinkle_s_px) && m->deform_uv && m->tangents && fr->vertex_count == m->vertex_count;
}

/* The static table: irradiance.frag under FL_IRR_STATIC 1 (√albedo, triangle + 1; normal map, chart)
 * and 2 (the wrinkle maps), drawn over the covered texels and read back, once per LOD, size and
 * textures. */
static fl_status c_static(fl_pass *p, fl_frame *fr, const fl_mesh_view *m)
{
    irr_state *s = p->state;
    struct irr_static from;
    memset(&from, 0, sizeof from);
    from.epoch = fl_gl_epoch, from.flags = fr->surface_flags & 7u, from.lod = fr->lod, from.size = s->size;
    from.color = fr->color_tex, from.normal = fr->normal_tex, from.compress = fr->wrinkle_compress_tex, from.stretch = fr->wrinkle_stretch_tex;
    if (s->c_ready && !memcmp(&from, &s->c_from, sizeof from)) return FL_OK;
    release_c(p);
    const size_t n = (size_t)s->size * (size_t)s->size;
    if (!(s->irr_px = calloc(8 * n, sizeof(float)))) return fl_fail(FL_E_NOMEM, "irradiance pass: out of memory (%d² C targets)", s->size);
    p->cpu_bytes += 8 * n * sizeof(float);
    float *a = s->irr_px, *b = a + 4 * n;
    fl_status st = FL_OK;
    for (int pass = 1; pass <= ((from.flags & 6u) ? 2 : 1) && !st; pass++) {
        char head[96], defines[192];
        GLuint prog = 0;
        snprintf(head, sizeof head, "FL_VISIBLE\nFL_TEXSPACE\nFL_GRADS\nFL_SLOTS %d\nFL_IRR_STATIC %d", FL_VISIBLE_SLOTS, pass);
        fl_pass_state_defines(fr, head, defines, sizeof defines);
        st = fl_pass_program_variant(&s->vis_prog, 0, "irradiance (static)", "quad.vert", "irradiance.frag", defines, &prog);
        if (st) break;
        flgl.UseProgram(prog);
        irr_uniforms(prog, fr, 4);
        st = fl_visible_irradiance(p, &s->visible, fr, prog, s->fbo, s->size, &s->c_coverage);
        fl_pass_unbind(6 + FL_SURFACE_UNITS);
        if (st) break;
        flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo);
        flgl.PixelStorei(GL_PACK_ALIGNMENT, 4);
        flgl.ReadBuffer(GL_COLOR_ATTACHMENT0);
        flgl.ReadPixels(0, 0, s->size, s->size, GL_RGBA, GL_FLOAT, a);
        flgl.ReadBuffer(GL_COLOR_ATTACHMENT1);
        flgl.ReadPixels(0, 0, s->size, s->size, GL_RGBA, GL_FLOAT, b);
        flgl.ReadBuffer(GL_COLOR_ATTACHMENT0);
        flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
        if ((st = fl_gl_check("irradiance pass: static read-back"))) break;
        if (pass == 1) {
            int count = 0;
            for (size_t i = 0; i < n; i++) count += a[4 * i + 3] >= 1.0f;
            if (!(s->c_texels = calloc((size_t)count + 1, sizeof *s->c_texels))) {
                st = fl_fail(FL_E_NOMEM, "irradiance pass: out of memory (%d texels)", count);
                break;
            }
            p->cpu_bytes += (size_t)count * sizeof *s->c_texels;
            s->c_count = 0;
            for (size_t i = 0; i < n; i++) {
                if (a[4 * i + 3] < 1.0f) continue;
                fl_irr_texel *t = s->c_texels + s->c_count++;
                uint32_t tri = (uint32_t)a[4 * i + 3] - 1u;
                if (tri >= fr->index_count / 3) { st = fl_fail(FL_E_GL, "irradiance pass: texel %zu names triangle %u", i, tri); break; }
                fl_irr_texel_place(t, m, fr->indices, tri, (uint32_t)i, s->size);
                t->chart = b[4 * i + 3];
                memcpy(t->alb, a + 4 * i, 12), memcpy(t->nmap, b + 4 * i, 12);
            }
        } else {
            for (int k = 0; k < s->c_count; k++) {
                fl_irr_texel *t = s->c_texels + k;
                memcpy(t->wc, a + 4 * (size_t)t->texel, 12), memcpy(t->ws, b + 4 * (size_t)t->texel, 12);
            }
        }
    }
    memset(s->irr_px, 0, 8 * n * sizeof(float));   /* the C writes the covered texels only */
    if (st) { release_c(p); return st; }
    s->c_from = from, s->c_ready = 1;
    return FL_OK;
}

static void upload_c(irr_state *s)
{
    const size_t n = (size_t)s->size * (size_t)s->size;
    flgl.PixelStorei(GL_UNPACK_ALIGNMENT, 4);
    flgl.BindTexture(GL_TEXTURE_2D, s->irr);
    flgl.TexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, s->size, s->size, GL_RGBA, GL_FLOAT, s->irr_px);
    flgl.BindTexture(GL_TEXTURE_2D, s->stretch);
    flgl.TexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, s->size, s->size, GL_RGBA, GL_FLOAT, s->irr_px + 4 * n);
    flgl.BindTexture(GL_TEXTURE_2D, 0);
}

static fl_status draw_gl(fl_pass *p, fl_frame *fr);

/* fl_irradiance_set_cpu(2): the GL's irradiance of the same frame against the C's just computed */
static fl_status compare_gl(fl_pass *p, fl_frame *fr)
{
    irr_state *s = p->state;
    const size_t n = (size_t)s->size * (size_t)s->size;
    float *gl = malloc(8 * n * sizeof(float));
    if (!gl) return fl_fail(FL_E_NOMEM, "irradiance pass: out of memory (comparison)");
    fl_status st = draw_gl(p, fr);
    if (!st) {
        flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo);
        flgl.PixelStorei(GL_PACK_ALIGNMENT, 4);
        for (int t = 0; t < 2; t++) {
            flgl.ReadBuffer(GL_COLOR_ATTACHMENT0 + (GLenum)t);
            flgl.ReadPixels(0, 0, s->size, s->size, GL_RGBA, GL_FLOAT, gl + 4 * n * (size_t)t);
        }
        flgl.ReadBuffer(GL_COLOR_ATTACHMENT0);
        flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
        st = fl_gl_check("irradiance pass: comparison read-back");
    }
    fl_irr_compare c = {0};
    double big[2] = {0, 0}, d[2] = {0, 0}, sum = 0;
    for (size_t i = 0; i < n && !st; i++)
        for (int t = 0; t < 2; t++) {
            const float *a = s->irr_px + 4 * n * (size_t)t + 4 * i, *b = gl + 4 * n * (size_t)t + 4 * i;
            for (int k = 0; k < (t ? 2 : 3); k++) {
                double e = fabs(a[k] - b[k]);
                big[t] = fmax(big[t], fabs(b[k])), d[t] = fmax(d[t], e), sum += t ? 0.0 : e;
            }
            c.other += a[3] != b[3] || (t && a[2] != b[2]);
        }
    c.texels = s->c_count;
    c.irradiance = big[0] > 0 ? d[0] / big[0] : d[0], c.stretch = big[1] > 0 ? d[1] / big[1] : d[1];
    c.irradiance_mean = sum / (3.0 * (s->c_count ? s->c_count : 1)) / (big[0] > 0 ? big[0] : 1.0);
    c_compared = c;
    free(gl);
    if (!st) upload_c(s);   /* this frame's stays the C's */
    return st;
}

/* 1 (*done): the irradiance is this frame's, computed in C and uploaded */
static fl_status c_run(fl_pass *p, fl_frame *fr, int *done)
{
    irr_state *s = p->state;
    fl_mesh_view m;
    *done = 0;
    if (!c_irradiance || fl_package_lod(fr->pkg, fr->lod, &m) || !c_possible(fr, &m)) return FL_OK;
    fl_status st = c_static(p, fr, &m);
    if (st) return st;
    const size_t n = (size_t)s->size * (size_t)s->size;
    fl_irradiance_cpu(fr, s->size, s->c_texels, s->c_count, s->irr_px, s->irr_px + 4 * n);
    upload_c(s);
    st = fl_gl_check("irradiance pass: upload");
    if (!st && c_irradiance == 2) st = compare_gl(p, fr);
    if (!st) fr->coverage_depth = s->c_coverage, *done = 1;
    return st;
}

/* the CPU path's GL draw: each covered texel of the texture-space visibility buffer shaded once */
static fl_status draw_gl(fl_pass *p, fl_frame *fr)
{
    irr_state *s = p->state;
    char head[64], defines[160];
    GLuint prog = 0;
    snprintf(head, sizeof head, "FL_VISIBLE\nFL_TEXSPACE\nFL_GRADS\nFL_SLOTS %d", FL_VISIBLE_SLOTS);
    fl_pass_state_defines(fr, head, defines, sizeof defines);
    fl_status st = fl_pass_program_variant(&s->vis_prog, 0, "irradiance (visibility)", "quad.vert", "irradiance.frag", defines, &prog);
    if (st) return st;
    flgl.UseProgram(prog);
    irr_uniforms(prog, fr, 4);
    st = fl_visible_irradiance(p, &s->visible, fr, prog, s->fbo, s->size, &fr->coverage_depth);
    fl_pass_unbind(6 + FL_SURFACE_UNITS);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    return st ? st : fl_gl_check("irradiance pass");
}

static fl_status irr_run(fl_pass *p, fl_frame *fr)
{
    irr_state *s = p->state;
    fl_status st = FL_OK;
    if (!s->irr || s->size != fr->opt->texture_size) st = build(p, fr);
    if (!st && !s->chart_vbo[fr->lod]) st = add_charts(p, fr);
    GLuint prog = 0;
    char defines[160];
    if (!st && fr->displaced_vbo && fr->ibo && fr->displaced_px && fr->displaced_nrm) {   /* the CPU path: each covered texel once, no triangles drawn */
        struct irr_inputs in;
        if (unchanged(s, fr, &in)) {
            fr->coverage_depth = s->kept_coverage;
            fr->irradiance_tex = s->irr, fr->stretch_tex = s->stretch, fr->tex_w = fr->tex_h = s->size, fr->irradiance_gen = s->gen;
            if (s->kept_c) fr->irradiance_px = s->irr_px, fr->stretch_px = s->irr_px + 4 * (size_t)s->size * (size_t)s->size;
            return FL_OK;
        }
        s->kept = 0, s->kept_c = 0;
        int in_c = 0;
        if ((st = c_run(p, fr, &in_c))) return st;
        if (in_c) {
            fr->irradiance_tex = s->irr, fr->stretch_tex = s->stretch, fr->tex_w = fr->tex_h = s->size;
            fr->irradiance_px = s->irr_px, fr->stretch_px = s->irr_px + 4 * (size_t)s->size * (size_t)s->size;
            fr->irradiance_gen = s->gen = s->gen + 1 ? s->gen + 1 : 1;
            keep(s, fr, &in);
            s->kept_c = 1;
            return FL_OK;
        }
        if ((st = draw_gl(p, fr))) return st;
        fr->irradiance_tex = s->irr, fr->stretch_tex = s->stretch, fr->tex_w = fr->tex_h = s->size;
        fr->irradiance_gen = s->gen = s->gen + 1 ? s->gen + 1 : 1;
        keep(s, fr, &in);
        return FL_OK;
    }
    fl_pass_state_defines(fr, "FL_TEXSPACE", defines, sizeof defines);
    if (!st) st = fl_pass_face_variant(fr, &s->prog, "irradiance", "irradiance.frag", defines, &prog);
    if (st) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, s->fbo);
    flgl.Viewport(0, 0, s->size, s->size);
    flgl.ClearColor(0.0f, 0.0f, 0.0f, 0.0f);
    flgl.ClearDepth(1.0);
    flgl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    flgl.Enable(GL_DEPTH_TEST);   /* every fragment passes (the last one drawn stays); the depth marks coverage */
    flgl.DepthFunc(GL_ALWAYS);
    flgl.UseProgram(prog);
    irr_uniforms(prog, fr, 0);
    static const float identity[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    st = fl_pass_draw_face(fr, prog, identity);
    flgl.DepthFunc(GL_LESS);
    flgl.Disable(GL_DEPTH_TEST);
    fl_pass_unbind(2 + FL_SURFACE_UNITS);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    if (!st) fr->irradiance_tex = s->irr, fr->stretch_tex = s->stretch, fr->coverage_depth = s->depth, fr->tex_w = fr->tex_h = s->size;
    if (!st) fr->irradiance_gen = s->gen = s->gen + 1 ? s->gen + 1 : 1;
    return st ? st : fl_gl_check("irradiance pass");
}

const fl_pass_ops fl_pass_irradiance = {
    .name = "irradiance", .stage = FL_STAGE_IRRADIANCE, .min_quality = 3, .state_size = sizeof(irr_state),
    .run = irr_run, .release = release,
};
