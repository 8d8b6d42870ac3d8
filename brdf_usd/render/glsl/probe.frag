#version 330
// Evaluates the shaded BRDF at direction pairs given as two RGB32F textures (one pair per
// texel): the GLSL formulas checked directly against numpy and the reference vectors.
#include "edit.glsl"

uniform sampler2D u_wi;
uniform sampler2D u_wo;

out vec4 frag;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec3 wi = texelFetch(u_wi, p, 0).xyz;
    vec3 wo = texelFetch(u_wo, p, 0).xyz;
    frag = vec4(shade_rho(wi, wo), 1.0);
}
