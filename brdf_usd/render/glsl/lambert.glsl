// Lambertian diffuse: rho = diffuse / pi (brdf_usd/models/lambert.py). p[0] = diffuse.
vec3 analytic_rho(vec3 p[N_PARAMS], vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return vec3(0.0);
    return p[0] * INV_PI;
}

// No specular lobe: its sampling is the cosine's (the mixture then is all cosine).
vec3 lobe_sample(vec3 p[N_PARAMS], vec3 wo, vec2 u) {
    float r = sqrt(u.x);
    float phi = 2.0 * PI * u.y;
    return vec3(r * cos(phi), r * sin(phi), sqrt(max(1.0 - u.x, 0.0)));
}

float lobe_pdf(vec3 p[N_PARAMS], vec3 wi, vec3 wo) {
    return max(wi.z, 0.0) * INV_PI;
}
