// skin.glsl: skin specular and the output transform.
// Specular: Kelemen/Szirmay-Kalos (GPU Gems 3 ch. 14) with the Beckmann distribution and
// Schlick's Fresnel, two lobes: ρs · (N·L) · D(h) · F / |L + V|².
const float FL_PI = 3.14159265;
float fl_beckmann(float ndoth, float m)
{
    float c2 = max(ndoth * ndoth, 1e-4);
    float t2 = (1.0 - c2) / c2;
    return exp(-t2 / (m * m)) / (FL_PI * m * m * c2 * c2);
}
float fl_fresnel(float hdotv, float f0) { return f0 + (1.0 - f0) * pow(1.0 - hdotv, 5.0); }
float fl_skin_specular(vec3 n, vec3 l, vec3 v, vec2 m, float lobe_mix, float rho_s, float f0)
{
    float ndotl = dot(n, l);
    if (ndotl <= 0.0) return 0.0;
    vec3 h = l + v;
    vec3 hn = normalize(h);
    float ndoth = dot(n, hn);
    if (ndoth <= 0.0) return 0.0;
    float d = mix(fl_beckmann(ndoth, m.x), fl_beckmann(ndoth, m.y), lobe_mix);
    // × π: the diffuse terms here are albedo · E (no 1/π), so the BRDF is scaled to match
    return max(FL_PI * ndotl * rho_s * d * fl_fresnel(dot(hn, v), f0) / dot(h, h), 0.0);
}
// Filmic tone mapping (Narkowicz's fit of the ACES curve, with its 0.6 pre-exposure so that
// scene white lands where ACES puts it), then the sRGB transfer function.
vec3 fl_filmic(vec3 x)
{
    x *= 0.6;
    return clamp(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0);
}
vec3 fl_to_srgb(vec3 c)
{
    return mix(c * 12.92, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), c));
}
vec3 fl_from_srgb(vec3 c)
{
    return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), step(vec3(0.04045), c));
}
