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
