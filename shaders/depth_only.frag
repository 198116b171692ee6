#version 330 core
// depth_only.frag: the composition's depth pre-pass (fl_pass_final.c), colour writes off. Its
// vertex shader is the composition's own (gl_Position invariant), so the depths are the same.
out vec4 o_color;
void main() { o_color = vec4(0.0); }
