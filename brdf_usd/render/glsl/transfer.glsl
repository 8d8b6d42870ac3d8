// The residual transfers of brdf_usd/transfer.py (its docstring has the formulas and why), in
// BRDF units: c measured, f = rho(u_fit), e = rho(u_edit), eps the regulariser per channel,
// tau2 = tau^2 of "auto". Codes as brdf_usd.edit.transfer.TRANSFERS: 0 additive, 1 ratio, 2 auto.
// tests/render compares every pixel with the numpy evaluation through brdf_usd.edit.transfer.
float transfer1(int kind, float c, float f, float e, float eps, float tau2) {
    if (kind == 0) return max(c + (e - f), min(c, 0.0));
    float a = e + eps;
    float b = f + eps;
    if (kind == 1) return c * (a / b);
    if (a == b) return c;
    float eb = e * b;
    float ub = max(eb + (c - f) * a, 0.5 * c * a);
    float at = a * tau2;
    float d = a - b;
    return e + at * (ub - eb) / (at * b + d * d);
}

vec3 transfer_rho(int kind, vec3 c, vec3 f, vec3 e, vec3 eps, float tau2) {
    return vec3(transfer1(kind, c.r, f.r, e.r, eps.r, tau2),
                transfer1(kind, c.g, f.g, e.g, eps.g, tau2),
                transfer1(kind, c.b, f.b, e.b, eps.b, tau2));
}
