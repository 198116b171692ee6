// skin_surface.glsl: the shading normal, the hook the normal-map and wrinkle work fills in
// (issue 9, wt-9s): fl_surface_normal gets the interpolated displaced normal n, the
// TEXCOORD_0 tangent frame (t0, w0) and UV, the TANGENT frame (t, w) and the deformation UV;
// returns the normal-mapped, wrinkle-blended normal. Called by final.frag and
// irradiance.frag. Until it lands: the geometric normal. Uniforms it needs are bound by
// fl_pass_surface_uniforms (fl_render.c); u_quality lets it skip the maps below quality 1.
uniform int u_quality;
vec3 fl_surface_normal(vec3 n, vec3 t0, float w0, vec2 uv0, vec3 t, float w, vec2 duv)
{
    return normalize(n);
}
// The wrinkle debug view (paper fig. 15: compression s as colour); grey until wrinkles land.
vec3 fl_wrinkle_debug(vec2 duv) { return vec3(0.5); }
