// ABC (Low et al. 2012), as brdf_usd/models/abc.py:
// rho = kD/pi + F D G / (pi cos_i cos_o), D = A / (1 + B (1 - cos_h))^C,
// G = min(1, 2 cos_h cos_i / (wi.h), 2 cos_h cos_o / (wo.h)), unpolarized dielectric Fresnel
// of ior at wi.h. p[0] = diffuse (kD), p[1] = A, p[2].x = B, p[3].x = C, p[4].x = ior.
float fresnel_dielectric(float c, float eta) {
    float g2 = eta * eta - 1.0 + c * c;
    if (g2 < 0.0) return 1.0;
    float g = sqrt(g2);
    float a = (g - c) / (g + c);
    float b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0);
    return 0.5 * a * a * (1.0 + b * b);
}

vec3 analytic_rho(vec3 p[N_PARAMS], vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return vec3(0.0);
    vec3 h = normalize(wi + wo);
    float hk = dot(wi, h);
    // 1 - cos_h = sin_h^2 / (1 + cos_h): no cancellation in float32.
    float one_minus = sin2_z(h) / (1.0 + h.z);
    vec3 d = p[1] / pow(1.0 + p[2].x * one_minus, p[3].x);
    float g = min(1.0, min(2.0 * h.z * wi.z / hk, 2.0 * h.z * wo.z / dot(wo, h)));
    float f = fresnel_dielectric(hk, p[4].x);
    return p[0] * INV_PI + f * d * g / (PI * wi.z * wo.z);
}

// Sampling the specular lobe: h with density f(s) / (2 pi F(1)) per solid angle, s = 1 - cos_h,
// f(s) = (1 + B s)^-C (the shape of D), F(s) its integral from 0:
// F(s) = ((1 + B s)^(1 - C) - 1) / (B (1 - C)) (log(1 + B s) / B at C = 1), inverted in closed
// form; wi = reflect(-wo, h), pdf(wi) = pdf(h) / (4 wo.h).
float abc_integral(float s, float b, float c) {
    if (abs(1.0 - c) < 1e-3) return log(1.0 + b * s) / b;
    return (pow(1.0 + b * s, 1.0 - c) - 1.0) / (b * (1.0 - c));
}

vec3 lobe_sample(vec3 p[N_PARAMS], vec3 wo, vec2 u) {
    float b = max(p[2].x, 1e-4);
    float c = p[3].x;
    float f = u.x * abc_integral(1.0, b, c);
    float s = abs(1.0 - c) < 1e-3 ? (exp(b * f) - 1.0) / b
                                  : (pow(1.0 + f * b * (1.0 - c), 1.0 / (1.0 - c)) - 1.0) / b;
    float ch = clamp(1.0 - s, 0.0, 1.0);
    float sh = sqrt(max(s * (2.0 - s), 0.0));
    float phi = 2.0 * PI * u.y;
    return reflect(-wo, vec3(sh * cos(phi), sh * sin(phi), ch));
}

float lobe_pdf(vec3 p[N_PARAMS], vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return 0.0;
    float b = max(p[2].x, 1e-4);
    float c = p[3].x;
    vec3 h = normalize(wi + wo);
    float s = sin2_z(h) / (1.0 + h.z);
    float pdf_h = pow(1.0 + b * s, -c) / (2.0 * PI * abc_integral(1.0, b, c));
    return pdf_h / (4.0 * max(dot(wo, h), 1e-6));
}
