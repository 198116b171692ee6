// lights.glsl: the face's lights (key, fill, rim + a soft hemisphere ambient), set by
// fl_pass_lights (fl_render.c), and the diffuse irradiance they give a surface point.
// The key light alone casts the shadow (fl_shadow, shadow.glsl).
uniform vec3 u_light_dir[3];   // unit, model space, toward each light: key, fill, rim
uniform vec3 u_light_rgb[3];   // scene-linear radiance
uniform vec3 u_sky, u_ground;  // hemisphere ambient, above / below
uniform vec3 u_up;             // the face's up axis
uniform vec3 u_eye;            // camera position, model space
vec3 fl_ambient(vec3 n) { return mix(u_ground, u_sky, 0.5 + 0.5 * dot(n, u_up)); }
// E(n) with the key light's visibility `key_vis` (1 = lit)
vec3 fl_irradiance(vec3 n, float key_vis)
{
    vec3 e = fl_ambient(n);
    for (int i = 0; i < 3; i++) e += u_light_rgb[i] * max(dot(n, u_light_dir[i]), 0.0) * (i == 0 ? key_vis : 1.0);
    return e;
}
