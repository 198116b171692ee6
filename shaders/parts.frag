#version 330 core
// parts.frag: the parts' materials (fl_part_material order: skin, eye, teeth, gums, tongue,
// mouth, lashes, hidden), lit like the skin (lights.glsl: key, fill, rim, ambient; the key's
// shadow; filmic; sRGB). Per material: the eye's cornea a sharp wet highlight (Blinn-Phong,
// exponent 800, Schlick Fresnel) and the sclera a softer one; teeth a broad weak specular;
// gums and tongue a wet sheen. Inside the mouth ambient and direct light fall off with depth
// behind the lips (u_occ: the mouth plane, then depth), and the cavity itself stays dark.
#include "lights.glsl"
#include "shadow.glsl"
#include "skin.glsl"
in vec3 v_pos;
in vec3 v_nrm;
in vec2 v_uv;
in vec3 v_local;
uniform sampler2D u_tex;
uniform int u_material;
uniform vec3 u_occ_n;   // unit normal of the mouth plane, pointing out of the mouth
uniform vec2 u_occ;     // (plane offset w: n·p + w = 0 on the plane, depth over which light fades; 0 = off)
uniform float u_exposure;
out vec4 o_color;
const float IRIS_Z = 0.857;   // cos 31°: in part space the cornea is where z > this
float blinn(vec3 n, vec3 v, float e)
{
    float s = 0.0;
    for (int i = 0; i < 3; i++) {
        vec3 h = normalize(u_light_dir[i] + v);
        s += max(dot(n, h), 0.0) > 0.0 ? pow(max(dot(n, h), 0.0), e) * dot(u_light_rgb[i], vec3(0.333)) : 0.0;
    }
    return s;
}
void main()
{
    vec3 v = normalize(u_eye - v_pos);
    vec3 n = normalize(v_nrm);
    if (dot(n, v) < 0.0) n = -n;
    vec3 albedo = fl_from_srgb(texture(u_tex, vec2(v_uv.x, 1.0 - v_uv.y)).rgb);
    float vis = fl_shadow(v_pos);
    float occ = 1.0;
    if (u_occ.y > 0.0 && u_material != 1) {   // depth behind the lips, 0 at the plane
        float depth = max(-(dot(u_occ_n, v_pos) + u_occ.x), 0.0);
        occ = clamp(1.0 - depth / u_occ.y, 0.08, 1.0);
    }
    float fres = 0.04 + 0.96 * pow(1.0 - max(dot(n, v), 0.0), 5.0);
    vec3 c = albedo * fl_irradiance(n, vis) * occ;
    if (u_material == 1) {          // eye: wet cornea over the iris, glossy sclera
        bool cornea = v_local.z > IRIS_Z;
        c += vec3(cornea ? 3.0 * blinn(n, v, 800.0) + 0.3 * blinn(n, v, 60.0) : 0.25 * blinn(n, v, 90.0)) * vis
             + 0.06 * fres * u_sky;
    } else if (u_material == 2) {   // teeth
        c += vec3(0.15 * blinn(n, v, 40.0)) * occ * vis;
    } else if (u_material == 3 || u_material == 4) {   // gums, tongue
        c += vec3(0.2 * blinn(n, v, 60.0)) * occ * vis;
    } else if (u_material == 5) {   // mouth cavity
        c *= 0.4 * occ;
    }
    o_color = vec4(fl_to_srgb(fl_filmic(c * u_exposure)), 1.0);
}
