"""The lobe a preview samples its BRDF directions from, under an environment (MIS).

Every :class:`~brdf_usd.render.previews.Shading` has a model: the sampled lobe is that model's
at the shown parameters (the edit's for ``edited``, the fit's otherwise). A ``measured`` shading
without a fit gets a GGX lobe estimated from the table itself: the half-maximum angle
theta_1/2 of its specular peak along theta_h (theta_d = 10 degrees) gives alpha^2 =
sin^2 / (sqrt(2) - cos^2) of theta_1/2 (GGX's D(theta_1/2) = D(0) / 2), the peak above the
tail gives F0 = (peak - tail) 4 pi alpha^2 (GGX at the mirror direction, G ~ 1) and the tail
the diffuse albedo pi tail. The mixture weight of the lobe against the cosine is its share of
the two albedos (specular: F0, or for ABC 8 F0 integral D(cos_h) cos_h, see :func:`spec_albedo`),
kept within [0.2, 0.95] so neither strategy starves.
"""

from __future__ import annotations

import math

import numpy as np

_LUMA = np.array([0.2126, 0.7152, 0.0722])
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


def table_lobe(shading) -> dict:
    """GGX parameters of a measured table's specular peak (see the module docstring)."""
    th = np.radians(np.concatenate([np.linspace(0.0, 2.0, 41), np.linspace(2.1, 80.0, 400)]))
    td = math.radians(10.0)
    h = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], axis=-1)
    side = np.array([0.0, 1.0, 0.0])
    wi = math.cos(td) * h + math.sin(td) * side
    wo = math.cos(td) * h - math.sin(td) * side
    rho, measured = shading.lookup(wi, wo)
    y = np.where(measured, np.clip(np.asarray(rho, np.float64), 0.0, None) @ _LUMA, np.nan)
    ok = np.isfinite(y)
    if ok.sum() < 8:
        return {"diffuse": (0.5,) * 3, "specular": (0.04,) * 3, "roughness": 0.3}
    th, y = th[ok], y[ok]
    tail = float(np.min(y))
    peak = float(y[0])
    alpha2 = 0.09
    if peak > 1.5 * tail + 1e-9:
        below = np.nonzero(y < tail + 0.5 * (peak - tail))[0]
        if below.size:
            t = float(th[below[0]])
            c2 = math.cos(t) ** 2
            alpha2 = (1.0 - c2) / (math.sqrt(2.0) - c2)
    alpha2 = min(max(alpha2, 1e-6), 1.0)
    f0 = min(max((peak - tail) * 4.0 * math.pi * alpha2, 1e-3), 1.0)
    diffuse = min(max(math.pi * tail, 0.0), 1.0)
    return {"diffuse": (diffuse,) * 3, "specular": (f0,) * 3, "roughness": alpha2 ** 0.25}


def sampling_lobe(shading) -> tuple[str, dict, float]:
    """(model, parameters, lobe probability) of the lobe to sample for ``shading``."""
    from .previews import get_model

    if shading.shade == "measured" and shading.fit_params is None:
        model, params = "ggx", table_lobe(shading)
    else:
        model = shading.model
        raw = shading.edited_params if shading.shade == "edited" else shading.fit_params
        params = raw or {}
    params = get_model(model).check(params)
    return model, params, spec_probability(model, params)
