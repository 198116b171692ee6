#version 330 core
// final.frag: the composition drawn forward (fl_pass_final.c: displace.vert's path), each
// fragment shaded by fl_shade (skin_shade.glsl) with this draw's material.
#include "lights.glsl"
#include "shadow.glsl"
#include "skin_surface.glsl"
#include "skin.glsl"
#include "skin_shade.glsl"
in vec3 v_pos;
in vec3 v_nrm;
in vec2 v_uv;
in vec2 v_duv;
in vec4 v_tan;
in vec4 v_tan0;
flat in float v_chart;         // FL_CHARTS: this point's chart (fl_pass_irradiance.c)
uniform vec3 u_tint;
uniform vec2 u_rough;
uniform float u_lobe_mix, u_rho_s, u_f0;
uniform vec4 u_albedo_override;
out vec4 o_color;
void main()
{
    fl_material m = fl_material(u_tint, u_rough, u_lobe_mix, u_rho_s, u_f0, u_albedo_override, true);
    o_color = vec4(fl_shade(v_pos, v_nrm, v_uv, v_tan0, v_duv, v_tan, v_chart, m), 1.0);
}
