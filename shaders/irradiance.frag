#version 330 core
// irradiance.frag: the face drawn in texture space (FL_TEXSPACE: at the deformation UV).
// Target 0: irradiance from every light (the key's shadowed) times √albedo, the part of the
// albedo applied before scattering (d'Eon & Luebke; final.frag applies the other √). A = 1:
// this texel is on the surface. Target 1: the stretch, mm on the surface per texel along u
// and v (the blur's step), the chart id (the blur stays inside one chart) and coverage.
#include "lights.glsl"
#include "shadow.glsl"
#include "skin_surface.glsl"
#include "skin.glsl"
in vec3 v_pos;
in vec3 v_nrm;
in vec2 v_uv;
in vec2 v_duv;
in vec4 v_tan;
in vec4 v_tan0;
flat in float v_chart;
uniform sampler2D u_color;
uniform float u_mm_per_unit;
layout(location = 0) out vec4 o_irradiance;
layout(location = 1) out vec4 o_stretch;
void main()
{
    vec3 n = fl_surface_normal(normalize(v_nrm), v_tan0.xyz, v_tan0.w, v_uv, v_tan.xyz, v_tan.w, v_duv);
    vec3 albedo = fl_from_srgb(texture(u_color, vec2(v_uv.x, 1.0 - v_uv.y)).rgb);
    o_irradiance = vec4(fl_irradiance(n, fl_shadow(v_pos)) * sqrt(albedo), 1.0);
    o_stretch = vec4(length(dFdx(v_pos)) * u_mm_per_unit, length(dFdy(v_pos)) * u_mm_per_unit, v_chart, 1.0);
}
