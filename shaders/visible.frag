#version 330 core
// visible.frag: the composition's visibility buffer (fl_pass_visible.c): which triangle is the
// nearest at each pixel, and its material slot. Nothing is interpolated, so llvmpipe's cost per
// tiny triangle is close to a depth-only draw's.
uniform uint u_base;   // this draw's first triangle · FL_SLOTS + its slot + 1 (0 = no surface)
out vec4 o_id;
void main()
{
    uint id = u_base + uint(gl_PrimitiveID) * uint(FL_SLOTS);
    o_id = vec4(uvec4(id, id >> 8, id >> 16, id >> 24) & 255u) / 255.0;
}
