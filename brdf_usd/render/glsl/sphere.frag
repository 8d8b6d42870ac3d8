#version 330
// A unit sphere at the origin, ray-cast per pixel (pinhole camera), lit by up to MAX_LIGHTS
// directional lights per pass: L = sum_l rho(wi_l, wo) E_l max(cos_i, 0). The numpy reference
// (brdf_usd/render/reference.py) computes the same geometry from the same Camera and Lights.
// Pass 0 writes the background where the ray misses; later passes add (blending ONE, ONE).
#include "edit.glsl"

uniform vec2 u_resolution;
uniform vec3 u_eye;
uniform vec3 u_right;     // camera basis scaled: right * tan(fov/2) * aspect
uniform vec3 u_up;        // up * tan(fov/2)
uniform vec3 u_forward;
uniform vec3 u_background;
uniform int u_first;
uniform int u_count;
uniform vec3 u_light_dir[MAX_LIGHTS];   // unit, world space, towards the light
uniform vec3 u_light_rad[MAX_LIGHTS];   // irradiance at normal incidence (RGB)

out vec4 frag;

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
    vec3 sum = vec3(0.0);
    for (int i = 0; i < u_count; ++i) {
        vec3 l = u_light_dir[i];
        vec3 wi = vec3(dot(l, t), dot(l, s), dot(l, n));
        if (wi.z > 0.0) sum += shade_rho(wi, wo) * u_light_rad[i] * wi.z;
    }
    frag = vec4(sum, u_first == 0 ? 0.0 : 1.0);
}
