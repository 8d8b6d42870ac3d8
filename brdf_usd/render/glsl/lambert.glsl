// Lambertian diffuse: rho = diffuse / pi (brdf_usd/models/lambert.py). p[0] = diffuse.
vec3 analytic_rho(vec3 p[N_PARAMS], vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return vec3(0.0);
    return p[0] * INV_PI;
}
