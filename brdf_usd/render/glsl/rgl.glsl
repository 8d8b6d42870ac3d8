// RGL tensor-file lookup (Dupuy & Jakob 2018), the reconstruction of
// brdf_usd/measured/rgl/brdf.py (RglBrdf.evaluate_measured), which follows Mitsuba 3's `measured`:
// wo -> half vector -> half-vector square u -> inverse VNDF warp -> sample square, where rgb is
// interpolated (bilinear, and linear between the two nearest theta_i slices), clamped at 0 and
// scaled by ndf(u) / (4 sigma(wi)) to BRDF * cos(theta_o). All weights computed here in float
// from texelFetch, as the numpy code does. Every table is tiny (about 1 MB).
//   u_rgl_vndf, u_rgl_cond : R32F, width W, height S * H (slice k, row y at k H + y)
//   u_rgl_marg             : R32F, width H, height S
//   u_rgl_rgb              : RGB32F, width R, height T * R;  u_rgl_mask alike (R32F, 1 = measured)
//   u_rgl_ndf, u_rgl_sigma : R32F grids whose nodes sit at (i / (W - 1), j / (H - 1))
uniform sampler2D u_rgl_vndf;
uniform sampler2D u_rgl_cond;
uniform sampler2D u_rgl_marg;
uniform sampler2D u_rgl_rgb;
uniform sampler2D u_rgl_mask;
uniform sampler2D u_rgl_ndf;
uniform sampler2D u_rgl_sigma;
uniform float u_rgl_theta[RGL_MAX_THETA];
uniform int u_rgl_nt;
uniform int u_rgl_jacobian;

// Polar angle, stable near the pole. numpy uses Mitsuba's 2 asin(|d - z| / 2); Mesa lowers
// asin to a polynomial good to ~1e-4 only, atan is far closer, so the same angle through atan.
float rgl_elevation(vec3 d) {
    return atan(length(d.xy), d.z);
}

float rgl_bilinear(sampler2D grid, vec2 p) {
    ivec2 n = textureSize(grid, 0);
    vec2 g = p * vec2(n - 1);
    ivec2 i = ivec2(clamp(floor(g), vec2(0.0), vec2(n - 2)));
    vec2 f = g - vec2(i);
    float v00 = texelFetch(grid, i, 0).r;
    float v10 = texelFetch(grid, i + ivec2(1, 0), 0).r;
    float v01 = texelFetch(grid, i + ivec2(0, 1), 0).r;
    float v11 = texelFetch(grid, i + ivec2(1, 1), 0).r;
    return (1.0 - f.y) * ((1.0 - f.x) * v00 + f.x * v10) + f.y * ((1.0 - f.x) * v01 + f.x * v11);
}

// (table[k] (1 - w) + table[k + 1] w) at (x, y) of a slice-stacked texture of slice height h.
float rgl_slices(sampler2D t, int k, float w, int h, int x, int y) {
    return (1.0 - w) * texelFetch(t, ivec2(x, k * h + y), 0).r
        + w * texelFetch(t, ivec2(x, (k + 1) * h + y), 0).r;
}

// rho (rgb) and whether the nearest sample is measured (a = 1), pairs above the horizon.
vec4 rgl_lookup(vec3 wi, vec3 wo) {
    if (wi.z <= 0.0 || wo.z <= 0.0) return vec4(0.0);
    vec3 h = normalize(wi + wo);
    float theta_i = rgl_elevation(wi);
    float phi_i = atan(wi.y, wi.x);
    float theta_m = rgl_elevation(h);
    float phi_m = atan(h.y, h.x) - phi_i;
    float v = (phi_m + PI) / (2.0 * PI);
    vec2 u = vec2(sqrt(max(theta_m, 0.0) / HALF_PI), v - floor(v));
    // theta_i slice k and weight w (param_weights)
    int k = 0;
    for (int j = 1; j < u_rgl_nt - 1; ++j) {
        if (u_rgl_theta[j] <= theta_i) k = j;
    }
    float w = clamp((theta_i - u_rgl_theta[k]) / (u_rgl_theta[k + 1] - u_rgl_theta[k]), 0.0, 1.0);
    // the inverse VNDF warp (Warp2D.invert)
    ivec2 n = ivec2(textureSize(u_rgl_vndf, 0).x, textureSize(u_rgl_marg, 0).x);  // (W, H)
    vec2 g = u * vec2(n - 1);
    ivec2 p = ivec2(clamp(floor(g), vec2(0.0), vec2(n - 2)));
    vec2 f = g - vec2(p);
    float v00 = rgl_slices(u_rgl_vndf, k, w, n.y, p.x, p.y);
    float v10 = rgl_slices(u_rgl_vndf, k, w, n.y, p.x + 1, p.y);
    float v01 = rgl_slices(u_rgl_vndf, k, w, n.y, p.x, p.y + 1);
    float v11 = rgl_slices(u_rgl_vndf, k, w, n.y, p.x + 1, p.y + 1);
    float c0 = (1.0 - f.y) * v00 + f.y * v01;
    float c1 = (1.0 - f.y) * v10 + f.y * v11;
    float sx = f.x * (c0 + 0.5 * f.x * (c1 - c0))
        + (1.0 - f.y) * rgl_slices(u_rgl_cond, k, w, n.y, p.x, p.y)
        + f.y * rgl_slices(u_rgl_cond, k, w, n.y, p.x, p.y + 1);
    float r0 = rgl_slices(u_rgl_cond, k, w, n.y, n.x - 1, p.y);
    float r1 = rgl_slices(u_rgl_cond, k, w, n.y, n.x - 1, p.y + 1);
    float row = (1.0 - f.y) * r0 + f.y * r1;
    sx = row > 0.0 ? sx / row : 0.0;
    float sy = f.y * (r0 + 0.5 * f.y * (r1 - r0))
        + (1.0 - w) * texelFetch(u_rgl_marg, ivec2(p.y, k), 0).r
        + w * texelFetch(u_rgl_marg, ivec2(p.y, k + 1), 0).r;
    // the sample grid
    int r = textureSize(u_rgl_rgb, 0).x;
    vec2 s = vec2(sx, sy) * float(r - 1);
    int kn = w >= 0.5 ? k + 1 : k;
    ivec2 sn = ivec2(clamp(roundEven(s), vec2(0.0), vec2(float(r - 1))));
    float measured = texelFetch(u_rgl_mask, ivec2(sn.x, kn * r + sn.y), 0).r;
#ifdef MERL_NEAREST
    vec3 val = texelFetch(u_rgl_rgb, ivec2(sn.x, kn * r + sn.y), 0).rgb;
#else
    ivec2 q = ivec2(clamp(floor(s), vec2(0.0), vec2(float(r - 2))));
    vec2 e = s - vec2(q);
    vec3 val = vec3(0.0);
    for (int dk = 0; dk < 2; ++dk) {
        int y = (k + dk) * r + q.y;
        vec3 a = (1.0 - e.x) * texelFetch(u_rgl_rgb, ivec2(q.x, y), 0).rgb
            + e.x * texelFetch(u_rgl_rgb, ivec2(q.x + 1, y), 0).rgb;
        vec3 b = (1.0 - e.x) * texelFetch(u_rgl_rgb, ivec2(q.x, y + 1), 0).rgb
            + e.x * texelFetch(u_rgl_rgb, ivec2(q.x + 1, y + 1), 0).rgb;
        val += (dk == 0 ? 1.0 - w : w) * ((1.0 - e.y) * a + e.y * b);
    }
#endif
    val = max(val, 0.0);
    if (u_rgl_jacobian != 0) {
        float sigma = rgl_bilinear(u_rgl_sigma, vec2(sqrt(max(theta_i, 0.0) / HALF_PI),
                                                     (phi_i + PI) / (2.0 * PI)));
        val *= rgl_bilinear(u_rgl_ndf, u) / (4.0 * sigma);
    }
    return vec4(val / wo.z, measured);
}
