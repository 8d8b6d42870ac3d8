// MERL table lookup, the bin maths of brdf_usd/measured/merl.py (MerlBrdf.evaluate).
// u_table: RGBA32F 3D texture, x = phi_d (180), y = theta_d (90), z = theta_h (90), holding
// (rho * m, m) with m = 1 where the bin is measured (red channel raw >= 0), else 0; rho in 1/sr.
// MERL_NEAREST selects the nearest bin, otherwise the trilinear interpolation over measured
// neighbours (weights renormalised, phi_d periodic), both with the numpy code's clamping.
// MERL_HW_FILTER takes the trilinear weights from the texture unit (one fetch instead of 8).
uniform sampler3D u_table;

// Rusinkiewicz angles as coordinates.half_diff_from_directions, phi_d folded into [0, pi).
// Angles from atan(sin, cos), which stays accurate near 0 where acos does not in float32.
vec3 merl_angles(vec3 wi, vec3 wo) {
    vec3 h = normalize(wi + wo);
    float rh = length(h.xy);
    float theta_h = atan(rh, h.z);
    float c = rh > 0.0 ? h.x / rh : 1.0;
    float s = rh > 0.0 ? h.y / rh : 0.0;
    // d = Ry(-theta_h) Rz(-phi_h) wi, with cos/sin theta_h = h.z, rh.
    vec3 v = vec3(c * wi.x + s * wi.y, -s * wi.x + c * wi.y, wi.z);
    vec3 d = vec3(h.z * v.x - rh * v.z, v.y, rh * v.x + h.z * v.z);
    float theta_d = atan(length(d.xy), d.z);
    float phi_d = atan(d.y, d.x);
    phi_d = phi_d - PI * floor(phi_d / PI);
    return vec3(theta_h, theta_d, phi_d);
}

// rho (rgb) and whether any measured bin contributed (a > 0).
vec4 merl_lookup(vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return vec4(0.0);
    vec3 a = merl_angles(wi, wo);
#ifdef MERL_NEAREST
    ivec3 i = ivec3(clamp(sqrt(max(a.x, 0.0) / HALF_PI) * 90.0, 0.0, 89.0),
                    clamp(a.y / HALF_PI * 90.0, 0.0, 89.0),
                    clamp(a.z / PI * 180.0, 0.0, 179.0));
    vec4 t = texelFetch(u_table, ivec3(i.z, i.y, i.x), 0);
    return t.a > 0.0 ? vec4(t.rgb, 1.0) : vec4(0.0);
#else
    float x = clamp(sqrt(max(a.x, 0.0) / HALF_PI) * 90.0 - 0.5, 0.0, 89.0);
    float y = clamp(a.y / HALF_PI * 90.0 - 0.5, 0.0, 89.0);
#ifdef MERL_HW_FILTER
    // The same weights from the texture unit (LINEAR, phi_d repeating, the others clamped),
    // used only where its weights are exact floats (previews.hardware_filter_exact).
    vec4 acc = texture(u_table, vec3(a.z / PI, (y + 0.5) / 90.0, (x + 0.5) / 90.0));
#else
    float z = a.z / PI * 180.0 - 0.5;
    int x0 = min(int(floor(x)), 88);
    int y0 = min(int(floor(y)), 88);
    int z0 = int(floor(z));
    float fx = x - float(x0);
    float fy = y - float(y0);
    float fz = z - float(z0);
    int za = (z0 + 180) % 180;
    int zb = (z0 + 181) % 180;
    vec4 acc =
        (1.0 - fx) * ((1.0 - fy) * ((1.0 - fz) * texelFetch(u_table, ivec3(za, y0, x0), 0)
                                    + fz * texelFetch(u_table, ivec3(zb, y0, x0), 0))
                      + fy * ((1.0 - fz) * texelFetch(u_table, ivec3(za, y0 + 1, x0), 0)
                              + fz * texelFetch(u_table, ivec3(zb, y0 + 1, x0), 0)))
        + fx * ((1.0 - fy) * ((1.0 - fz) * texelFetch(u_table, ivec3(za, y0, x0 + 1), 0)
                              + fz * texelFetch(u_table, ivec3(zb, y0, x0 + 1), 0))
                + fy * ((1.0 - fz) * texelFetch(u_table, ivec3(za, y0 + 1, x0 + 1), 0)
                        + fz * texelFetch(u_table, ivec3(zb, y0 + 1, x0 + 1), 0)));
#endif
    return acc.a > 0.0 ? vec4(acc.rgb / acc.a, 1.0) : vec4(0.0);
#endif
}
