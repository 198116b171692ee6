/* fl_pass_final.c: the composition (final.frag) into the application's framebuffer: the
 * displaced face with skin diffuse (blurred irradiance when the scatter pass ran), two-lobe
 * specular, key/fill/rim + ambient, filmic tone mapping and sRGB. Always runs. The material
 * comes from fr->material (issue 11 draws each part with its own: final_draw per range). */
#include "fl_pass.h"

#include <stdio.h>

typedef struct final_state { fl_pass_variants prog, depth; fl_visible *visible; } final_state;

/* one draw of the composition with material m, depth-tested with `depth_func` (GL_LEQUAL after the pre-pass) */
static fl_status final_draw(fl_pass *p, const fl_frame *fr, const fl_material *m, GLenum depth_func)
{
    final_state *s = p->state;
    GLuint prog = 0;
    int scatter = m->scatter && fr->scatter_tex;
    char head[64], defines[160];
    snprintf(head, sizeof head, "FL_CHARTS\nFL_SCATTER_ON %d\nFL_DEBUG %d", scatter, (int)fr->opt->debug);
    fl_pass_state_defines(fr, head, defines, sizeof defines);
    fl_status st = fl_pass_face_variant(fr, &s->prog, "final", "final.frag", defines, &prog);
    if (st) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, (GLuint)fr->target_fbo);
    flgl.Viewport(fr->viewport[0], fr->viewport[1], fr->viewport[2], fr->viewport[3]);
    flgl.UseProgram(prog);
    fl_pass_bind(prog, "u_color", 0, fr->color_tex);
    fl_pass_bind(prog, "u_scatter", 1, fr->scatter_tex);
    fl_pass_bind(prog, "u_stretch", 7, fr->stretch_tex);
    fl_pass_bind(prog, "u_irradiance", 8, fr->irradiance_tex);
    fl_pass_shadow_uniforms(prog, fr, 2);
    fl_pass_lights(prog, fr);
    fl_pass_surface_uniforms(prog, fr, 3);
    flgl.Uniform3f(flgl.GetUniformLocation(prog, "u_tint"), m->albedo_tint[0], m->albedo_tint[1], m->albedo_tint[2]);
    flgl.Uniform2f(flgl.GetUniformLocation(prog, "u_rough"), m->roughness[0], m->roughness[1]);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_lobe_mix"), m->lobe_mix);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_rho_s"), m->specular);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_f0"), m->f0);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_exposure"), fr->opt->exposure);
    flgl.Uniform4f(flgl.GetUniformLocation(prog, "u_albedo_override"), m->albedo_override[0], m->albedo_override[1],
                   m->albedo_override[2], m->albedo_override[3]);
    flgl.Enable(GL_DEPTH_TEST);
    flgl.DepthFunc(depth_func);
    st = fl_pass_draw_face(fr, prog, fr->view->mvp);
    fl_pass_unbind(3 + FL_SURFACE_UNITS + 2);   /* 0..8 */
    return st ? st : fl_gl_check("final composition");
}

/* depth_prog = 0: the composition of each range (after the depth pre-pass: GL_LEQUAL); else only its depth with that program */
static fl_status draw_ranges(fl_pass *p, fl_frame *fr, GLuint depth_prog)
{
    if (!fr->ranges) return depth_prog ? fl_pass_draw_face(fr, depth_prog, fr->view->mvp) : final_draw(p, fr, fr->material, GL_LEQUAL);
    /* a model's own parts (issue 11): one draw per material range */
    fl_frame sub = *fr;
    fl_status st = FL_OK;
    for (int i = 0; i < fr->range_count && !st; i++) {
        if (fr->ranges[i].hidden || !fr->ranges[i].count) continue;
        sub.first_index = fr->ranges[i].first, sub.index_count = fr->ranges[i].count;
        st = depth_prog ? fl_pass_draw_face(&sub, depth_prog, fr->view->mvp) : final_draw(p, &sub, &fr->ranges[i].material, GL_LEQUAL);
    }
    return st;
}

/* Depth first (a program with no shading, colour writes off), then the shading where the
 * depth is the nearest: llvmpipe shades every fragment that passes the depth test when it is
 * drawn, 1.8 per visible pixel on ICT at 512² without it. */
static fl_status final_run(fl_pass *p, fl_frame *fr)
{
    final_state *s = p->state;
    if (fr->displaced_vbo && fr->ibo) return fl_visible_compose(p, &s->visible, fr);
    GLuint depth = 0;
    fl_status st = fl_pass_face_variant(fr, &s->depth, "final depth", "depth_only.frag", "FL_CHARTS", &depth);
    if (st) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, (GLuint)fr->target_fbo);
    flgl.Viewport(fr->viewport[0], fr->viewport[1], fr->viewport[2], fr->viewport[3]);
    flgl.Enable(GL_DEPTH_TEST);
    flgl.DepthFunc(GL_LESS);
    flgl.ColorMask(GL_FALSE, GL_FALSE, GL_FALSE, GL_FALSE);
    st = draw_ranges(p, fr, depth);
    flgl.ColorMask(GL_TRUE, GL_TRUE, GL_TRUE, GL_TRUE);
    if (!st) st = draw_ranges(p, fr, 0);
    flgl.DepthFunc(GL_LESS);
    flgl.UseProgram(0);
    return st;
}

/* Eyes glossy and wet, teeth enamel, gums and tongue wet tissue, the mouth's inside dark and
 * matte, lashes dark hair; none of them takes the skin's subsurface blur. */
void fl_part_composition_material(fl_part_material kind, const float colour[3], fl_material *m)
{
    *m = fl_material_skin;
    if (kind == FL_MAT_SKIN) return;
    m->scatter = 0;
    m->albedo_override[0] = colour[0], m->albedo_override[1] = colour[1], m->albedo_override[2] = colour[2];
    m->albedo_override[3] = 1.0f;
    static const struct { float r0, r1, mix, spec, f0; } k[FL_MAT_COUNT] = {
        [FL_MAT_EYE] = {0.08f, 0.25f, 0.3f, 0.9f, 0.025f},   [FL_MAT_TEETH] = {0.25f, 0.5f, 0.3f, 0.35f, 0.04f},
        [FL_MAT_GUMS] = {0.2f, 0.45f, 0.2f, 0.35f, 0.028f},  [FL_MAT_TONGUE] = {0.2f, 0.45f, 0.2f, 0.35f, 0.028f},
        [FL_MAT_MOUTH] = {0.5f, 0.7f, 0.1f, 0.02f, 0.02f},   [FL_MAT_LASHES] = {0.35f, 0.6f, 0.2f, 0.1f, 0.046f},
        [FL_MAT_HIDDEN] = {0.3f, 0.5f, 0.1f, 0.0f, 0.02f}};
    if ((int)kind > 0 && kind < FL_MAT_COUNT)
        m->roughness[0] = k[kind].r0, m->roughness[1] = k[kind].r1, m->lobe_mix = k[kind].mix,
        m->specular = k[kind].spec, m->f0 = k[kind].f0;
}

static void final_release(fl_pass *p)
{
    final_state *s = p->state;
    fl_visible_release(p, &s->visible);
}

const fl_pass_ops fl_pass_final = {
    .name = "final", .stage = FL_STAGE_DRAW, .min_quality = 0, .state_size = sizeof(final_state),
    .run = final_run, .release = final_release,
};
