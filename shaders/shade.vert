#version 330 core
// shade.vert: vertices already displaced on the CPU (the CPU path / no vertex texture fetch).
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_nrm;
layout(location = 3) in vec2 a_uv0;
uniform mat4 u_mvp;
out vec3 v_pos;
out vec3 v_nrm;
out vec2 v_uv;
void main()
{
    v_pos = a_pos;
    v_nrm = a_nrm;
    v_uv = a_uv0;
    gl_Position = u_mvp * vec4(a_pos, 1.0);
}
