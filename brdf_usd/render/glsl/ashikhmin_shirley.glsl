// Ashikhmin-Shirley 2000, isotropic (nu = nv = exponent), as brdf_usd/models/ashikhmin_shirley.py:
// rho = 28 Rd / (23 pi) (1 - Rs) (1 - (1 - cos_i/2)^5) (1 - (1 - cos_o/2)^5)
//     + (n + 1) / (8 pi) cos_h^n / ((wi.h) max(cos_i, cos_o)) F(wi.h), Schlick F with Rs.
// p[0] = diffuse (Rd), p[1] = specular (Rs), p[2].x = exponent (n).
vec3 analytic_rho(vec3 p[N_PARAMS], vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return vec3(0.0);
    vec3 h = normalize(wi + wo);
    float n = p[2].x;
    float hk = dot(wi, h);
    vec3 rs = p[1];
    vec3 diffuse = (28.0 / (23.0 * PI)) * p[0] * (1.0 - rs)
        * (1.0 - pow5(1.0 - 0.5 * wi.z)) * (1.0 - pow5(1.0 - 0.5 * wo.z));
    float lobe = (n + 1.0) / (8.0 * PI) * pow(max(h.z, 0.0), n) / (hk * max(wi.z, wo.z));
    vec3 f = rs + (1.0 - rs) * pow5(clamp(1.0 - hk, 0.0, 1.0));
    return diffuse + lobe * f;
}

// Sampling the specular lobe: cos_h = u^(1 / (n + 1)), pdf(h) = (n + 1) / (2 pi) cos_h^n,
// wi = reflect(-wo, h), pdf(wi) = pdf(h) / (4 wo.h) (Ashikhmin & Shirley 2000, section 3).
vec3 lobe_sample(vec3 p[N_PARAMS], vec3 wo, vec2 u) {
    float c = pow(max(u.x, 1e-30), 1.0 / (p[2].x + 1.0));
    float s = sqrt(max(1.0 - c * c, 0.0));
    float phi = 2.0 * PI * u.y;
    return reflect(-wo, vec3(s * cos(phi), s * sin(phi), c));
}

float lobe_pdf(vec3 p[N_PARAMS], vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return 0.0;
    vec3 h = normalize(wi + wo);
    float n = p[2].x;
    return (n + 1.0) / (2.0 * PI) * pow(max(h.z, 0.0), n) / (4.0 * max(dot(wo, h), 1e-6));
}
