/* fl_pass_final.c: the composition (final.frag) into the application's framebuffer: the
 * displaced face with skin diffuse (blurred irradiance when the scatter pass ran), two-lobe
 * specular, key/fill/rim + ambient, filmic tone mapping and sRGB. Always runs. The material
 * comes from fr->material (issue 11 draws each part with its own: fl_pass_final_draw). */
#include "fl_pass.h"

typedef struct final_state { fl_gl_cached_program prog[2]; } final_state;

fl_status fl_pass_final_draw(fl_pass *p, const fl_frame *fr, const fl_material *m)
{
    final_state *s = p->state;
    GLuint prog = 0;
    fl_status st = fl_pass_face_program(fr, s->prog, "final", "final.frag", "FL_CHARTS", &prog);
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
    int scatter = m->scatter && fr->scatter_tex;
    flgl.Uniform1i(flgl.GetUniformLocation(prog, "u_scatter_on"), scatter);
    flgl.Uniform1i(flgl.GetUniformLocation(prog, "u_debug"), (int)fr->opt->debug);
    fl_pass_surface_uniforms(prog, fr, 3);
    flgl.Uniform3f(flgl.GetUniformLocation(prog, "u_tint"), m->albedo_tint[0], m->albedo_tint[1], m->albedo_tint[2]);
    flgl.Uniform2f(flgl.GetUniformLocation(prog, "u_rough"), m->roughness[0], m->roughness[1]);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_lobe_mix"), m->lobe_mix);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_rho_s"), m->specular);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_f0"), m->f0);
    flgl.Uniform1f(flgl.GetUniformLocation(prog, "u_exposure"), fr->opt->exposure);
    flgl.Enable(GL_DEPTH_TEST);
    flgl.DepthFunc(GL_LESS);
    st = fl_pass_draw_face(fr, prog, fr->view->mvp);
    fl_pass_unbind(3 + FL_SURFACE_UNITS + 2);   /* 0..8 */
    return st ? st : fl_gl_check("final composition");
}

static fl_status final_run(fl_pass *p, fl_frame *fr) { return fl_pass_final_draw(p, fr, fr->material); }

const fl_pass_ops fl_pass_final = {
    .name = "final", .stage = FL_STAGE_DRAW, .min_quality = 0, .state_size = sizeof(final_state),
    .run = final_run,
};
