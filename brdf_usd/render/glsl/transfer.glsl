// The residual transfers of brdf_usd/edit/transfer.py (its docstring has the formulas and why),
// in BRDF units: c measured, f = rho(u_fit), e = rho(u_edit), es = rho at the edited lobe with
// the fit's colours, eps the regulariser per channel, tau2 = tau^2 of "auto". Codes as
// brdf_usd.edit.transfer.TRANSFERS: 0 additive, 1 ratio, 2 auto. The energy factors of
// brdf_usd/edit/energy.py: energy_scaled(t, wi, wo) = t q(theta_i) q(theta_o) p(theta_h) from
// u_energy.
// tests/render compares every pixel with the numpy evaluation through brdf_usd.edit.transfer.
float transfer1(int kind, float c, float f, float e, float es, float eps, float tau2) {
    if (kind == 0) return max(c + (e - f), min(c, 0.0));
    float a = e + eps;
    float b = f + eps;
    if (kind == 1) return c * (a / b);
    if (a == b) return c;
    if (c < 0.0) return max(c + (e - f), c);
    float k = es + eps;
    float eb = e * b;
    float ub = max(eb + (c - f) * a, 0.5 * c * a);
    float akt = a * k * tau2;
    float d = a - k;
    return e + akt * (ub - eb) / (b * (akt + d * d));
}

vec3 transfer_rho(int kind, vec3 c, vec3 f, vec3 e, vec3 es, vec3 eps, float tau2) {
    return vec3(transfer1(kind, c.r, f.r, e.r, es.r, eps.r, tau2),
                transfer1(kind, c.g, f.g, e.g, es.g, eps.g, tau2),
                transfer1(kind, c.b, f.b, e.b, es.b, eps.b, tau2));
}

#ifndef ENERGY_NODES  // the previews define it as brdf_usd.edit.energy.NODES
#define ENERGY_NODES 24
#endif
uniform vec3 u_energy[2 * ENERGY_NODES];  // q over theta_i and theta_o, then p over theta_h

// theta of a direction as atan(|xy|, z): acos of a float z near 1 loses the angle, where p
// changes fastest (the peak).
vec3 energy_node(int first, vec3 d) {
    float x = atan(length(d.xy), max(d.z, 0.0)) * (float(ENERGY_NODES - 1) / HALF_PI);
    int j = clamp(int(floor(x)), 0, ENERGY_NODES - 2);
    return mix(u_energy[first + j], u_energy[first + j + 1], clamp(x - float(j), 0.0, 1.0));
}

// The factor applies to positive values only (measurement noise below zero keeps its value).
vec3 energy_scaled(vec3 t, vec3 wi, vec3 wo) {
    vec3 h = wi + wo;
    if (dot(h, h) <= 0.0) h = vec3(0.0, 0.0, 1.0);
    vec3 k = energy_node(0, wi) * energy_node(0, wo) * energy_node(ENERGY_NODES, h);
    return mix(t, t * k, step(0.0, t));
}
