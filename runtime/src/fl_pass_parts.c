/* fl_pass_parts.c: the parts pass, after the composition. Each part (eyeball, teeth, gums,
 * tongue, mouth cavity) is a static mesh drawn with parts.vert / parts.frag at the matrix
 * the face computed (fl_face_parts_matrices: the CPU reference of where each part is), lit
 * by the same lights, key-light shadow, filmic tone mapping and sRGB as the skin
 * (lights.glsl, shadow.glsl, skin.glsl), shaded by its material: the eye's wet cornea a
 * sharp highlight, teeth a soft specular, and inside the mouth the light falls off with
 * depth behind the lips (the cavity's rim plane). */
#include "fl_pass.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct part_gl {
    GLuint vao, vbo, ibo, tex;
    uint32_t index_count;
    fl_part_material material;
    fl_part_kind kind;
} part_gl;

typedef struct parts_state {
    int n;
    part_gl part[FL_MAX_PARTS];
    fl_gl_cached_program prog;
} parts_state;

static fl_status upload(fl_pass *p, const fl_package *pkg, int i, part_gl *g)
{
    fl_mesh_view m;
    fl_part_info info;
    fl_status st = fl_package_part_mesh(pkg, i, &m);
    if (!st) st = fl_package_part_info(pkg, i, &info);
    if (st) return st;
    g->material = info.material, g->kind = info.kind, g->index_count = m.index_count;
    size_t nv = m.vertex_count, bytes = nv * (3 + 3 + 2) * sizeof(float);
    flgl.GenVertexArrays(1, &g->vao);
    flgl.BindVertexArray(g->vao);
    flgl.GenBuffers(1, &g->vbo);
    flgl.BindBuffer(GL_ARRAY_BUFFER, g->vbo);
    flgl.BufferData(GL_ARRAY_BUFFER, (GLsizeiptr)bytes, NULL, GL_STATIC_DRAW);
    flgl.BufferSubData(GL_ARRAY_BUFFER, 0, (GLsizeiptr)(nv * 12), m.positions);
    flgl.BufferSubData(GL_ARRAY_BUFFER, (GLintptr)(nv * 12), (GLsizeiptr)(nv * 12), m.normals);
    flgl.BufferSubData(GL_ARRAY_BUFFER, (GLintptr)(nv * 24), (GLsizeiptr)(nv * 8), m.uv0);
    flgl.VertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 0, (const void *)0);
    flgl.VertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 0, (const void *)(nv * 12));
    flgl.VertexAttribPointer(3, 2, GL_FLOAT, GL_FALSE, 0, (const void *)(nv * 24));
    flgl.EnableVertexAttribArray(0), flgl.EnableVertexAttribArray(1), flgl.EnableVertexAttribArray(3);
    flgl.GenBuffers(1, &g->ibo);
    flgl.BindBuffer(GL_ELEMENT_ARRAY_BUFFER, g->ibo);
    flgl.BufferData(GL_ELEMENT_ARRAY_BUFFER, (GLsizeiptr)(m.index_count * 4u), m.indices, GL_STATIC_DRAW);
    flgl.BindVertexArray(0);
    flgl.BindBuffer(GL_ARRAY_BUFFER, 0), flgl.BindBuffer(GL_ELEMENT_ARRAY_BUFFER, 0);
    p->gpu_bytes += bytes + m.index_count * 4u;
    /* the part's texture, or one white texel (the shader's material colour alone) */
    const fl_part *q = &pkg->parts[i];
    static const uint8_t white[4] = {255, 255, 255, 255};
    int tw = q->texture.rgba ? q->texture.w : 1, th = q->texture.rgba ? q->texture.h : 1;
    st = fl_gl_texture_2d(GL_RGBA8, tw, th, GL_RGBA, GL_UNSIGNED_BYTE, q->texture.rgba ? q->texture.rgba : white, 1,
                          &g->tex);
    if (st) return st;
    p->gpu_bytes += (size_t)tw * (size_t)th * 4, p->textures++;
    return fl_gl_check("upload part");
}

static fl_status parts_init(fl_pass *p, fl_frame *fr)
{
    parts_state *s = p->state;
    s->n = fl_package_part_count(fr->pkg);
    p->enabled = s->n > 0;
    for (int i = 0; i < s->n; i++) {
        fl_status st = upload(p, fr->pkg, i, &s->part[i]);
        if (st) return st;
    }
    fr->parts = s->n > 0 ? s : NULL;   /* the shadow pass draws them too */
    return FL_OK;
}

/* Each visible part at its matrix (u_model); the program's other uniforms are the caller's. */
static void draw_parts(const parts_state *s, const fl_frame *fr, GLuint pr, GLint loc_mat)
{
    GLint loc_model = flgl.GetUniformLocation(pr, "u_model");
    for (int i = 0; i < s->n && i < fr->part_count; i++) {
        const part_gl *g = &s->part[i];
        if (g->material == FL_MAT_HIDDEN) continue;
        flgl.UniformMatrix4fv(loc_model, 1, GL_FALSE, fr->part_matrices + 16 * i);
        if (loc_mat >= 0) flgl.Uniform1i(loc_mat, (GLint)g->material), fl_pass_bind(pr, "u_tex", 0, g->tex);
        flgl.BindVertexArray(g->vao);
        flgl.DrawElements(GL_TRIANGLES, (GLsizei)g->index_count, GL_UNSIGNED_INT, 0);
    }
    flgl.BindVertexArray(0);
}

fl_status fl_pass_parts_draw(const fl_frame *fr, GLuint prog)
{
    if (!fr->parts || !fr->part_matrices || fr->part_count <= 0) return FL_OK;
    flgl.UseProgram(prog);
    draw_parts(fr->parts, fr, prog, -1);
    return fl_gl_check("parts draw (shadow)");
}

static void parts_release(fl_pass *p)
{
    parts_state *s = p->state;
    for (int i = 0; i < s->n; i++) {
        part_gl *g = &s->part[i];
        if (g->vao) flgl.DeleteVertexArrays(1, &g->vao);
        if (g->vbo) flgl.DeleteBuffers(1, &g->vbo);
        if (g->ibo) flgl.DeleteBuffers(1, &g->ibo);
        if (g->tex) flgl.DeleteTextures(1, &g->tex);
    }
    s->n = 0;
}

/* The mouth's occlusion plane from the cavity's current matrix: its rim (part origin) and
 * forward axis; light is gone 0.8 cavity depths behind it. */
static void occlusion(const parts_state *s, const float *mats, float occ[5])
{
    occ[0] = 0, occ[1] = 0, occ[2] = 1, occ[3] = 0, occ[4] = 0;
    for (int i = 0; i < s->n; i++) {
        if (s->part[i].kind != FL_PART_MOUTH) continue;
        const float *m = mats + 16 * i;
        float len = sqrtf(m[8] * m[8] + m[9] * m[9] + m[10] * m[10]);
        if (!(len > 0.0f)) continue;
        occ[0] = m[8] / len, occ[1] = m[9] / len, occ[2] = m[10] / len;
        occ[3] = -(occ[0] * m[12] + occ[1] * m[13] + occ[2] * m[14]);
        occ[4] = 0.8f * len;
    }
}

static fl_status parts_run(fl_pass *p, fl_frame *fr)
{
    parts_state *s = p->state;
    if (!fr->part_matrices || fr->part_count <= 0) return FL_OK;   /* parts off */
    fl_status st = fl_gl_cached(&s->prog, "parts", "parts.vert", "parts.frag");
    if (st) return st;
    GLuint pr = s->prog.id;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, (GLuint)fr->target_fbo);
    flgl.Viewport(fr->viewport[0], fr->viewport[1], fr->viewport[2], fr->viewport[3]);
    flgl.UseProgram(pr);
    fl_pass_lights(pr, fr);
    fl_pass_shadow_uniforms(pr, fr, 1);
    float occ[5];
    occlusion(s, fr->part_matrices, occ);
    flgl.UniformMatrix4fv(flgl.GetUniformLocation(pr, "u_mvp"), 1, GL_FALSE, fr->view->mvp);
    flgl.Uniform3f(flgl.GetUniformLocation(pr, "u_occ_n"), occ[0], occ[1], occ[2]);
    flgl.Uniform2f(flgl.GetUniformLocation(pr, "u_occ"), occ[3], occ[4]);
    flgl.Uniform1f(flgl.GetUniformLocation(pr, "u_exposure"), fr->opt->exposure);
    flgl.Enable(GL_DEPTH_TEST);
    flgl.DepthFunc(GL_LESS);
    draw_parts(s, fr, pr, flgl.GetUniformLocation(pr, "u_material"));
    fl_pass_unbind(2);
    return fl_gl_check("parts draw");
}

const fl_pass_ops fl_pass_parts = {
    .name = "parts", .stage = FL_STAGE_PARTS, .min_quality = 0, .state_size = sizeof(parts_state),
    .init = parts_init, .run = parts_run, .release = parts_release,
};
