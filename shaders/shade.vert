#version 330 core
// shade.vert: vertices already displaced on the CPU (the CPU path / no vertex texture fetch).
invariant gl_Position;   // the composition's depth pre-pass draws it with another fragment shader
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_nrm;
layout(location = 2) in vec4 a_tan;
layout(location = 3) in vec2 a_uv0;
layout(location = 4) in vec2 a_duv;
layout(location = 7) in vec4 a_tan0;
uniform mat4 u_mvp;
out vec3 v_pos;
out vec3 v_nrm;
out vec2 v_uv;
out vec2 v_duv;     // deformation UV: the texture space of the render passes
out vec4 v_tan;     // TANGENT (deformation frame)
out vec4 v_tan0;    // TEXCOORD_0 frame
#if defined(FL_TEXSPACE) || defined(FL_CHARTS)   // render passes (fl_pass.h): the vertex's chart
layout(location = 13) in float a_chart;
flat out float v_chart;
#endif
void main()
{
    v_pos = a_pos;
    v_nrm = a_nrm;
    v_uv = a_uv0;
    v_duv = a_duv;
    v_tan = a_tan;
    v_tan0 = a_tan0;
#if defined(FL_TEXSPACE) || defined(FL_CHARTS)
    v_chart = a_chart;
#endif
#ifdef FL_TEXSPACE   // texture-space passes: rasterise at the deformation UV
    gl_Position = vec4(a_duv * 2.0 - 1.0, 0.0, 1.0);
#else
    gl_Position = u_mvp * vec4(a_pos, 1.0);
#endif
}
