"""The lobe a preview samples its BRDF directions from, under an environment (MIS).

Every :class:`~brdf_usd.render.previews.Shading` has a model: the sampled lobe is that model's
at the shown parameters (the edit's for ``edited``, the fit's otherwise). A ``measured`` shading
without a fit gets a GGX lobe estimated from the table itself: the half-maximum angle
theta_1/2 of its specular peak along theta_h (theta_d = 10 degrees) gives alpha^2 =
sin^2 / (sqrt(2) - cos^2) of theta_1/2 (GGX's D(theta_1/2) = D(0) / 2), the peak above the
tail gives F0 = (peak - tail) 4 pi alpha^2 (GGX at the mirror direction, G ~ 1) and the tail
the diffuse albedo pi tail. Tables with a sharp coat over a broad lobe (car paints) get a second
GGX lobe from the energy of the peak: theta_90, within which 90% of the integral of
(rho - tail) cos sin d theta_h lies, gives alpha = tan(theta_90) / 3 (GGX's visible-normal CDF
tan^2 / (alpha^2 + tan^2) is 0.9 there); it is used when it is over twice as wide as the first,
and the lobes then share the specular probability. The mixture weight of the lobes against the
cosine is their share of the two albedos (specular: F0, or for ABC 8 F0 integral
D(cos_h) cos_h, see :func:`spec_albedo`), kept within [0.2, 0.95] so no strategy starves.
"""

from __future__ import annotations

import math

import numpy as np

from ..colour import REC709_LUMINANCE

_LUMA = REC709_LUMINANCE
#: Bounds of the probability of sampling the lobe rather than the cosine.
SPEC_PROB = (0.2, 0.95)


def _lum(v) -> float:
    return float(np.broadcast_to(np.asarray(v, np.float64), 3) @ _LUMA)


def spec_albedo(model: str, params: dict) -> float:
    """Approximate luminance albedo of the model's specular lobe at normal incidence."""
    if model in ("ggx", "ashikhmin_shirley"):
        return _lum(params["specular"])
    if model == "abc":
        eta = float(params["ior"])
        f0 = ((eta - 1.0) / (eta + 1.0)) ** 2
        s = np.linspace(0.0, 1.0, 4097)  # s = 1 - cos_h
        d = _lum(params["A"]) / (1.0 + float(params["B"]) * s) ** float(params["C"])
        return float(min(8.0 * f0 * np.trapezoid(d * (1.0 - s), s), 1.0))
    return 0.0


def spec_probability(model: str, params: dict) -> float:
    """Probability of sampling the lobe rather than the cosine (0 for Lambert)."""
    if model == "lambert":
        return 0.0
    s = spec_albedo(model, params)
    d = _lum(params["diffuse"])
    p = s / max(s + d, 1e-12)
    return float(min(max(p, SPEC_PROB[0]), SPEC_PROB[1]))


def table_lobes(shading) -> list[dict]:
    """GGX parameters of a measured table's specular peak, and of its broad lobe when it has
    one distinct from the peak (see the module docstring)."""
    th = np.radians(np.concatenate([np.linspace(0.0, 2.0, 41), np.linspace(2.1, 85.0, 400)]))
    td = math.radians(10.0)
    h = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], axis=-1)
    side = np.array([0.0, 1.0, 0.0])
    wi = math.cos(td) * h + math.sin(td) * side
    wo = math.cos(td) * h - math.sin(td) * side
    rho, measured = shading.lookup(wi, wo)
    y = np.where(measured, np.clip(np.asarray(rho, np.float64), 0.0, None) @ _LUMA, np.nan)
    ok = np.isfinite(y)
    if ok.sum() < 8:
        return [{"diffuse": (0.5,) * 3, "specular": (0.04,) * 3, "roughness": 0.3}]
    th, y = th[ok], y[ok]
    tail = float(np.min(y))
    peak = float(y[0])
    alpha2 = 0.09
    broad = None
    if peak > 1.5 * tail + 1e-9:
        below = np.nonzero(y < tail + 0.5 * (peak - tail))[0]
        if below.size:
            c2 = math.cos(float(th[below[0]])) ** 2
            alpha2 = (1.0 - c2) / (math.sqrt(2.0) - c2)
        mass = np.concatenate([[0.0], np.cumsum(
            0.5 * np.diff(th) * ((y - tail) * np.cos(th) * np.sin(th))[1:]
            + 0.5 * np.diff(th) * ((y - tail) * np.cos(th) * np.sin(th))[:-1])])
        if mass[-1] > 0:
            t90 = float(np.interp(0.9 * mass[-1], mass, th))
            broad = min(max(math.tan(t90) / 3.0, 1e-3), 1.0)
    alpha2 = min(max(alpha2, 1e-6), 1.0)
    f0 = min(max((peak - tail) * 4.0 * math.pi * alpha2, 1e-3), 1.0)
    diffuse = min(max(math.pi * tail, 0.0), 1.0)
    lobe = {"diffuse": (diffuse,) * 3, "specular": (f0,) * 3, "roughness": alpha2 ** 0.25}
    if broad is None or broad <= 2.0 * math.sqrt(alpha2):
        return [lobe]
    return [lobe, {**lobe, "roughness": math.sqrt(broad)}]


def sampling_lobe(shading) -> tuple[str, list[tuple[dict, float]]]:
    """(model, [(parameters, probability)] of the one or two lobes to sample for ``shading``);
    the cosine gets the rest of the probability."""
    from .shading import get_model

    if shading.shade == "measured" and shading.fit_params is None:
        model, found = "ggx", table_lobes(shading)
    else:
        model = shading.model
        raw = shading.edited_params if shading.shade == "edited" else shading.fit_params
        found = [raw or {}]
    m = get_model(model)
    lobes = [m.check(p) for p in found]
    prob = spec_probability(model, lobes[0])
    return model, [(p, prob / len(lobes)) for p in lobes]
