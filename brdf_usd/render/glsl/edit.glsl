// What a preview shows, selected at compile time (brdf_usd.render.previews.Shading):
//   SHADE_MEASURED  the measured table
//   SHADE_ANALYTIC  the analytic model at u_fit
//   SHADE_EDITED    the differential edit, as brdf_usd/edit.py applies it to the table: the
//                   transfer u_transfer (transfer.glsl) of the measurement from rho(u_fit) to
//                   rho(u_edit) where measured, blended toward rho(u_edit) by u_blend; left as
//                   it is where nothing is measured.
// The transferred value is multiplied by the edit's energy factors (energy_factor, u_energy)
// before the blend. A parameter change is a uniform update (u_fit, u_edit, u_shape, u_blend,
// u_transfer, u_eps, u_tau2, u_energy), never a table rebuild.
// The measured lookup is MERL's (merl.glsl) or, with FORMAT_RGL, the RGL warp (rgl.glsl).
#include "common.glsl"
#include MODEL_SOURCE
#if defined(SHADE_MEASURED) || defined(SHADE_EDITED)
#ifdef FORMAT_RGL
#include "rgl.glsl"
#define measured_lookup rgl_lookup
#else
#include "merl.glsl"
#define measured_lookup merl_lookup
#endif
#endif

#include "transfer.glsl"

uniform vec3 u_fit[N_PARAMS];
uniform vec3 u_edit[N_PARAMS];
uniform vec3 u_shape[N_PARAMS];
uniform float u_blend;
uniform int u_transfer;
uniform vec3 u_eps;
uniform float u_tau2;

vec3 shade_rho(vec3 wi, vec3 wo) {
#if defined(SHADE_MEASURED)
    return measured_lookup(wi, wo).rgb;
#elif defined(SHADE_ANALYTIC)
    return analytic_rho(u_fit, wi, wo);
#else
    vec4 m = measured_lookup(wi, wo);
    if (m.a <= 0.0) return m.rgb;  // nothing measured: left as it is (0 for MERL)
    vec3 re = analytic_rho(u_edit, wi, wo);
    vec3 e = transfer_rho(u_transfer, m.rgb, analytic_rho(u_fit, wi, wo), re,
                          analytic_rho(u_shape, wi, wo), u_eps, u_tau2) * energy_factor(wi, wo);
    return mix(e, re, u_blend);
#endif
}
