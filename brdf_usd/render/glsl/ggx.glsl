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

// Sampling the specular lobe: visible normals of GGX (Heitz 2018, "Sampling the GGX
// distribution of visible normals"), wi = reflect(-wo, h); pdf(wi) = G1(wo) D(h) / (4 cos_o).
vec3 lobe_sample(vec3 p[N_PARAMS], vec3 wo, vec2 u) {
    float a = max(p[2].x * p[2].x, 1e-4);
    vec3 vh = normalize(vec3(a * wo.x, a * wo.y, wo.z));
    float len2 = dot(vh.xy, vh.xy);
    vec3 t1 = len2 > 0.0 ? vec3(-vh.y, vh.x, 0.0) * inversesqrt(len2) : vec3(1.0, 0.0, 0.0);
    vec3 t2 = cross(vh, t1);
    float r = sqrt(u.x);
    float phi = 2.0 * PI * u.y;
    float x = r * cos(phi);
    float s = 0.5 * (1.0 + vh.z);
    float y = (1.0 - s) * sqrt(max(1.0 - x * x, 0.0)) + s * r * sin(phi);
    vec3 nh = x * t1 + y * t2 + sqrt(max(1.0 - x * x - y * y, 0.0)) * vh;
    vec3 h = normalize(vec3(a * nh.x, a * nh.y, max(nh.z, 1e-6)));
    return reflect(-wo, h);
}

float lobe_pdf(vec3 p[N_PARAMS], vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return 0.0;
    float a = max(p[2].x * p[2].x, 1e-4);
    float a2 = a * a;
    vec3 h = normalize(wi + wo);
    float t = h.z * h.z * a2 + sin2_z(h);
    float d = a2 / (PI * t * t);
    return ggx_g1(wo.z, a2) * d / (4.0 * wo.z);
}
