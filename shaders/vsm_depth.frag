#version 330 core
// vsm_depth.frag: the two moments of light depth for the variance shadow map. The second
// adds the depth's variance over the texel from its slope, so a lit slanted surface is not
// its own occluder (Donnelly & Lauritzen's bias, no constant offset needed).
out vec2 o_moments;
void main()
{
    float z = gl_FragCoord.z;
    float dx = dFdx(z), dy = dFdy(z);
    o_moments = vec2(z, z * z + 0.25 * (dx * dx + dy * dy));
}
