#version 330 core
// visible_copy.frag: the visibility composition's colour and depth into the application's
// framebuffer (fl_pass_visible.c), where a surface is; elsewhere the framebuffer stays as it was.
// FL_DEPTH_TARGET: the framebuffer has a depth buffer, whose GL_LESS test never passes depth 1 (no
// surface), so no discard (one doubles llvmpipe's cost).
uniform sampler2D u_shaded, u_depth;
uniform ivec2 u_origin;   // the viewport's corner in the framebuffer
out vec4 o_color;
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy) - u_origin;
    float d = texelFetch(u_depth, p, 0).r;
#ifndef FL_DEPTH_TARGET
    if (d >= 1.0) discard;
#endif
    o_color = texelFetch(u_shaded, p, 0);
    gl_FragDepth = d;
}
