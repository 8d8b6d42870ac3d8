#version 330
// The unit sphere of sphere.frag lit by a lat-long environment, integrated by multiple
// importance sampling (Veach 1997, power heuristic): each sample i draws one direction from
// the environment's distribution (marginal/conditional CDFs, environment.py) and one from the
// BRDF's (a mixture of the cosine and the model's lobe at u_lobe, weight u_spec_prob), and adds
//   w_e f(wi_e) L(wi_e) cos_e / p_e + w_b f(wi_b) L(wi_b) cos_b / p_b,  w_x = p_x^2 / (p_e^2 + p_b^2).
// Samples: a Hammersley set shared by all pixels, rotated per pixel (Cranley-Patterson) by a
// hash of the pixel, so noise is fine grain and deterministic. Pass k renders samples
// u_sample_first .. +u_sample_count of u_samples; passes add (blending ONE, ONE).
#include "edit.glsl"

uniform vec2 u_resolution;
uniform vec3 u_eye;
uniform vec3 u_right;
uniform vec3 u_up;
uniform vec3 u_forward;
uniform vec3 u_background;
uniform int u_first;
uniform int u_sample_first;
uniform int u_sample_count;
uniform int u_samples;
uniform vec3 u_lobe[N_PARAMS];     // the model's parameters that shape the sampled lobe
uniform float u_spec_prob;         // probability of sampling the lobe rather than the cosine
uniform vec3 u_lobe2[N_PARAMS];    // a second lobe of the same model (measured tables)
uniform float u_spec_prob2;        // its probability (0: none)
uniform sampler2D u_env;           // RGBA32F: radiance, density over (u, v) (mean 1)
uniform sampler2D u_env_rows;      // RG32F (H + 1) x 1: marginal CDF over rows, guide table
uniform sampler2D u_env_cols;      // RG32F (W + 1) x H: each row's conditional CDF, guide

out vec4 frag;

uint hash(uint x) {  // lowbias32 (Wellons)
    x ^= x >> 16; x *= 0x7feb352du;
    x ^= x >> 15; x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

float radical_inverse2(uint i) {
    i = (i << 16u) | (i >> 16u);
    i = ((i & 0x55555555u) << 1u) | ((i & 0xAAAAAAAAu) >> 1u);
    i = ((i & 0x33333333u) << 2u) | ((i & 0xCCCCCCCCu) >> 2u);
    i = ((i & 0x0F0F0F0Fu) << 4u) | ((i & 0xF0F0F0F0u) >> 4u);
    i = ((i & 0x00FF00FFu) << 8u) | ((i & 0xFF00FF00u) >> 8u);
    return float(i) * 2.3283064365386963e-10;
}

float radical_inverse3(uint i) {
    float f = 1.0 / 3.0;
    float r = 0.0;
    while (i > 0u) {
        r += f * float(i % 3u);
        i /= 3u;
        f /= 3.0;
    }
    return r;
}

float to_unit(uint x) {
    return float(x >> 8) * (1.0 / 16777216.0);
}

// The largest index k in [0, n) with cdf[k] <= u of a row of CDF values (cdf[0] = 0), searched
// between the guide table's bounds for u's 1/n cell (environment.guided_cdf).
int search(sampler2D cdf, int row, int n, float u) {
    int j = min(int(u * float(n)), n - 1);
    int lo = int(texelFetch(cdf, ivec2(j, row), 0).g);
    int hi = int(texelFetch(cdf, ivec2(j + 1, row), 0).g);
    while (lo < hi) {
        int mid = (lo + hi + 1) / 2;
        if (texelFetch(cdf, ivec2(mid, row), 0).r <= u) lo = mid; else hi = mid - 1;
    }
    return lo;
}

// A sample's contribution, or 0 where it is not finite: a direction of zero measure (the map's
// pole, where its density is 1 / sin(theta) = inf, a grazing 1 / cos) must not poison a pixel.
vec3 finite_or_zero(vec3 c) {
    return any(isinf(c)) || any(isnan(c)) ? vec3(0.0) : c;
}

// Radiance and solid-angle density of the map towards world direction d.
vec4 env_lookup(vec3 d) {
    ivec2 size = textureSize(u_env, 0);
    float v = acos(clamp(d.y, -1.0, 1.0)) / PI;
    float u = atan(d.x, -d.z) / (2.0 * PI) + 0.5;
    ivec2 px = ivec2(int(floor(u * float(size.x))) % size.x,
                     clamp(int(floor(v * float(size.y))), 0, size.y - 1));
    vec4 t = texelFetch(u_env, px, 0);
    float sin_t = max(length(d.xz), 1e-6);
    return vec4(t.rgb, t.a / (2.0 * PI * PI * sin_t));
}

// A direction drawn from the map's distribution (world space), with its radiance and density.
vec3 env_sample(vec2 r, out vec4 le) {
    ivec2 size = textureSize(u_env, 0);
    int row = search(u_env_rows, 0, size.y, r.x);
    float r0 = texelFetch(u_env_rows, ivec2(row, 0), 0).r;
    float r1 = texelFetch(u_env_rows, ivec2(row + 1, 0), 0).r;
    float fv = clamp((r.x - r0) / max(r1 - r0, 1e-30), 0.0, 1.0);
    int col = search(u_env_cols, row, size.x, r.y);
    float c0 = texelFetch(u_env_cols, ivec2(col, row), 0).r;
    float c1 = texelFetch(u_env_cols, ivec2(col + 1, row), 0).r;
    float fu = clamp((r.y - c0) / max(c1 - c0, 1e-30), 0.0, 1.0);
    float v = (float(row) + fv) / float(size.y);
    float u = (float(col) + fu) / float(size.x);
    float theta = PI * v;
    float phi = 2.0 * PI * (u - 0.5);
    float st = sin(theta);
    vec4 t = texelFetch(u_env, ivec2(col, row), 0);
    le = vec4(t.rgb, t.a / (2.0 * PI * PI * max(st, 1e-6)));
    return vec3(st * sin(phi), cos(theta), -st * cos(phi));
}

vec3 cosine_sample(vec2 u) {
    float r = sqrt(u.x);
    float phi = 2.0 * PI * u.y;
    return vec3(r * cos(phi), r * sin(phi), sqrt(max(1.0 - u.x, 0.0)));
}

float brdf_pdf(vec3 wi, vec3 wo) {
    if (wi.z <= 0.0) return 0.0;
    float p = (1.0 - u_spec_prob - u_spec_prob2) * wi.z * INV_PI
        + u_spec_prob * lobe_pdf(u_lobe, wi, wo);
    return u_spec_prob2 > 0.0 ? p + u_spec_prob2 * lobe_pdf(u_lobe2, wi, wo) : p;
}

void main() {
    vec2 ndc = gl_FragCoord.xy / u_resolution * 2.0 - 1.0;
    vec3 d = normalize(u_forward + ndc.x * u_right + ndc.y * u_up);
    float b = dot(u_eye, d);
    float disc = b * b - (dot(u_eye, u_eye) - 1.0);
    if (disc < 0.0) {
        if (u_first == 0) discard;
        frag = vec4(u_background, 0.0);
        return;
    }
    vec3 n = normalize(u_eye + (-b - sqrt(disc)) * d);
    vec3 t;
    vec3 s;
    onb(n, t, s);
    vec3 wo = vec3(dot(-d, t), dot(-d, s), dot(-d, n));
    uvec2 pix = uvec2(gl_FragCoord.xy);
    uint seed = hash(pix.x + hash(pix.y));
    vec2 rot_b = vec2(to_unit(hash(seed ^ 0x1u)), to_unit(hash(seed ^ 0x2u)));
    vec2 rot_e = vec2(to_unit(hash(seed ^ 0x3u)), to_unit(hash(seed ^ 0x4u)));
    float rot_l = to_unit(hash(seed ^ 0x5u));
    vec3 sum = vec3(0.0);
    if (wo.z > 0.0) {
        for (int k = 0; k < u_sample_count; ++k) {
            uint i = uint(u_sample_first + k);
            vec2 h = vec2((float(i) + 0.5) / float(u_samples), radical_inverse2(i));
            // environment sample
            vec4 le;
            vec3 l = env_sample(fract(h.yx + rot_e), le);
            vec3 wi = vec3(dot(l, t), dot(l, s), dot(l, n));
            if (wi.z > 0.0) {
                float pb = brdf_pdf(wi, wo);
                float w = le.a * le.a / (le.a * le.a + pb * pb);
                sum += finite_or_zero(shade_rho(wi, wo) * le.rgb * (wi.z * w / le.a));
            }
            // BRDF sample
            vec2 ub = fract(h + rot_b);
            float pick = fract(radical_inverse3(i) + rot_l);
            wi = pick < u_spec_prob ? lobe_sample(u_lobe, wo, ub)
               : pick < u_spec_prob + u_spec_prob2 ? lobe_sample(u_lobe2, wo, ub)
               : cosine_sample(ub);
            if (wi.z > 0.0) {
                float pb = brdf_pdf(wi, wo);
                vec4 lb = env_lookup(wi.x * t + wi.y * s + wi.z * n);
                if (pb > 0.0) {
                    float w = pb * pb / (lb.a * lb.a + pb * pb);
                    sum += finite_or_zero(shade_rho(wi, wo) * lb.rgb * (wi.z * w / pb));
                }
            }
        }
    }
    frag = vec4(sum / float(u_samples), u_first == 0 ? 0.0 : 1.0);
}
