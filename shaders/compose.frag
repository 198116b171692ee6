#version 330 core
// compose.frag: expression map E = sum_i a_i * A_i * D_i over one batch of maps (eq. 7).
// Texel-exact (texelFetch): the texel grid of every map is the target's. Batches add up
// through blending (RGB: add, A: max), so A = 1 wherever some active map covers the texel.
#define FL_COMPOSE_BATCH 32
uniform sampler2DArray u_maps;
uniform int u_count;
uniform int u_layer[FL_COMPOSE_BATCH];
uniform float u_weight[FL_COMPOSE_BATCH];
uniform ivec4 u_region[FL_COMPOSE_BATCH];   // x0, y0, x1, y1 inclusive, row 0 = first texel row
out vec4 o_color;
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec3 sum = vec3(0.0);
    float covered = 0.0;
    for (int i = 0; i < u_count; i++) {
        ivec4 r = u_region[i];
        if (p.x < r.x || p.y < r.y || p.x > r.z || p.y > r.w) continue;
        vec4 t = texelFetch(u_maps, ivec3(p, u_layer[i]), 0);
        sum += u_weight[i] * (t.a * t.rgb);
        if (t.a > 0.0) covered = 1.0;
    }
    o_color = vec4(sum, covered);
}
