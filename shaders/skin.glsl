// skin.glsl: skin specular and the output transform.
// Specular: Kelemen/Szirmay-Kalos (GPU Gems 3 ch. 14) with the Beckmann distribution and
// Schlick's Fresnel, two lobes: ρs · (N·L) · D(h) · F / |L + V|², D = mix of the lobes'
// exp(−tan²θh / m²) / (π m² cos⁴θh). Written with one division per light: llvmpipe runs the
// composition's shading per pixel on the CPU, where the three lights' specular was a quarter of it.
float fl_skin_specular(vec3 n, vec3 l, vec3 v, vec2 m, float lobe_mix, float rho_s, float f0)
{
    float ndotl = dot(n, l);
    if (ndotl <= 0.0) return 0.0;
    vec3 h = l + v;
    float hh = dot(h, h), ih = inversesqrt(hh);
    float ndoth = dot(n, h) * ih;
    if (ndoth <= 0.0) return 0.0;
    float c2 = max(ndoth * ndoth, 1e-4);
    float q = 1.0 / (c2 * hh);   // 1/cos²θh = q·|h|², 1/(cos⁴θh·|h|²) = q/cos²θh
    float ic2 = q * hh, t2 = ic2 - 1.0;
    vec2 im = 1.0 / (m * m);
    float d = mix(exp(-t2 * im.x) * im.x, exp(-t2 * im.y) * im.y, lobe_mix);   // π·D·cos⁴θh
    float x = 1.0 - dot(h, v) * ih, x2 = x * x;
    float f = f0 + (1.0 - f0) * (x2 * x2 * x);   // Schlick, (1 − H·V)⁵
    // × π: the diffuse terms here are albedo · E (no 1/π), so the BRDF is scaled to match
    return max(ndotl * rho_s * d * f * q * ic2, 0.0);
}
// Filmic tone mapping (Narkowicz's fit of the ACES curve, with its 0.6 pre-exposure so that
// scene white lands where ACES puts it), then the sRGB transfer function.
vec3 fl_filmic(vec3 x)
{
    x *= 0.6;
    return clamp(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0);
}
// The sRGB curves without pow, which llvmpipe computes as a log2 and an exp2 per channel
// (~10% of the composition's shading): fitted over their power segments in square roots,
// max error 0.011/255 out (to), 0.17% relative in (from); the linear segments as they are.
vec3 fl_to_srgb(vec3 c)
{
    vec3 s1 = sqrt(c), s2 = sqrt(s1), s3 = sqrt(s2);   // c^½, c^¼, c^⅛ for 1.055·c^(1/2.4) − 0.055
    vec3 hi = 0.64236202 * s1 + 0.71211377 * s2 - 0.33687114 * s3 - 0.01756159 * c;
    return mix(c * 12.92, hi, step(vec3(0.0031308), c));
}
vec3 fl_from_srgb(vec3 c)
{
    vec3 t = (c + 0.055) / 1.055;   // t^2.4 fitted in t^2.5, t², t³
    vec3 hi = t * t * (1.08149167 * sqrt(t) + 0.07185781 - 0.15504876 * t);
    return mix(c / 12.92, hi, step(vec3(0.04045), c));
}
