#version 330 core
// parts.vert: a static part (eyeball, teeth, gums, tongue, mouth cavity) at its current
// matrix (rest placement × jaw rotation or gaze, computed on the CPU by fl_part_matrix).
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_nrm;
layout(location = 3) in vec2 a_uv0;
uniform mat4 u_mvp;     // model space -> clip
uniform mat4 u_model;   // part space -> model space
out vec3 v_pos;         // model space
out vec3 v_nrm;
out vec2 v_uv;
out vec3 v_local;       // part space (the eye's cornea is where local z is large)
void main()
{
    vec4 p = u_model * vec4(a_pos, 1.0);
    v_pos = p.xyz;
    v_nrm = normalize(transpose(inverse(mat3(u_model))) * a_nrm);
    v_uv = a_uv0;
    v_local = a_pos;
    gl_Position = u_mvp * p;
}
