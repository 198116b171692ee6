#version 330 core
// shade.frag: simple shading, Lambert (two lights) over the colour texture; full skin
// shading is a later stage. Lighting in model space.
in vec3 v_pos;
in vec3 v_nrm;
in vec2 v_uv;
uniform sampler2D u_color;
uniform vec3 u_light;   // unit, towards the key light
uniform vec3 u_eye;     // camera position
out vec4 o_color;
void main()
{
    vec3 n = normalize(v_nrm);
    vec3 to_eye = normalize(u_eye - v_pos);
    if (dot(n, to_eye) < 0.0) n = -n;   // back faces of open meshes
    vec3 albedo = texture(u_color, vec2(v_uv.x, 1.0 - v_uv.y)).rgb;
    float key = max(dot(n, u_light), 0.0);
    float fill = max(dot(n, to_eye), 0.0);
    vec3 c = albedo * (0.12 + 0.68 * key + 0.25 * fill);
    o_color = vec4(c, 1.0);
}
