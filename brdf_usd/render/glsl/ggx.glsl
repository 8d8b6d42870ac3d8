// GGX (Walter et al. 2007) + Lambert, as brdf_usd/models/ggx.py:
// rho = diffuse/pi + F(wi.h) D(h) G1(wi) G1(wo) / (4 cos_i cos_o), alpha = roughness^2,
// D = alpha^2 / (pi (cos_h^2 (alpha^2 - 1) + 1)^2), Schlick F with F0 = specular.
// p[0] = diffuse, p[1] = specular, p[2].x = roughness.
float ggx_g1(float c, float a2) {
    return 2.0 * c / (c + sqrt(a2 + (1.0 - a2) * c * c));
}

vec3 analytic_rho(vec3 p[N_PARAMS], vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return vec3(0.0);
    vec3 h = normalize(wi + wo);
    float alpha = p[2].x * p[2].x;
    float a2 = alpha * alpha;
    // cos_h^2 (a2 - 1) + 1 written as cos_h^2 a2 + sin_h^2: no cancellation in float32.
    float t = h.z * h.z * a2 + sin2_z(h);
    float d = a2 / (PI * t * t);
    float k = d * ggx_g1(wi.z, a2) * ggx_g1(wo.z, a2) / (4.0 * wi.z * wo.z);
    float w = pow5(clamp(1.0 - dot(wi, h), 0.0, 1.0));
    return p[0] * INV_PI + k * (p[1] + (1.0 - p[1]) * w);
}
