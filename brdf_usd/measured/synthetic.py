"""Synthetic "measured-like" MERL tables with known parameters.

For tests, benchmarks and the built-in demo: a physically based two-lobe material that behaves
like a measurement — a GGX base lobe (Schlick F0 = ``specular``) over a Burley diffuse with its
grazing retro-reflection, under an optional clear coat (a second, sharper GGX lobe with exact
dielectric Fresnel that also darkens what lies below it) — sampled at the MERL bin centres,
with small multiplicative noise and unmeasured bins (below the horizon, near-grazing bins and
random holes). The analytic models miss the coat, the retro-reflection and the noise, so a fit
is close but never exact; with ``coat=0, retro=False, noise=0, holes=0`` the table is exactly
GGX + Lambert and a fit must recover ``diffuse``, ``specular`` and ``roughness``.
"""

from __future__ import annotations

import numpy as np

from ..models.base import dielectric_fresnel, local_frame
from ..models.ggx import ggx_ndf, smith_g1
from .merl import N_BINS, MerlBrdf, bin_directions

#: Presets of the generator by name (``usdbrdf demo`` uses these).
SYNTHETIC_MATERIALS: dict[str, dict] = {
    "gold": {
        "diffuse": (0.0, 0.0, 0.0), "specular": (0.95, 0.64, 0.27), "roughness": 0.28,
        "coat": 0.0, "retro": False,
    },
    "red_plastic": {
        "diffuse": (0.45, 0.04, 0.03), "specular": (0.04, 0.04, 0.04), "roughness": 0.35,
        "coat": 1.0, "coat_roughness": 0.12,
    },
    "blue_satin": {
        "diffuse": (0.05, 0.09, 0.35), "specular": (0.08, 0.09, 0.12), "roughness": 0.55,
        "coat": 0.0,
    },
}

DEFAULTS: dict = {
    "diffuse": (0.3, 0.2, 0.1),
    "specular": (0.5, 0.4, 0.3),
    "roughness": 0.3,
    "coat": 0.0,
    "coat_roughness": 0.1,
    "coat_ior": 1.5,
    "retro": True,
    "noise": 0.01,
    "holes": 0.002,
    "grazing_deg": 87.0,
}


def two_lobe_rho(truth: dict, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """The generator's noise-free BRDF (..., 3) in 1/sr for parameters ``truth``."""
    t = {**DEFAULTS, **truth}
    cos_i, cos_o, _, cos_h, cos_d, above = local_frame(wi, wo)
    ci = np.clip(cos_i, 1e-9, 1.0)
    co = np.clip(cos_o, 1e-9, 1.0)
    alpha = t["roughness"] ** 2
    f0 = np.asarray(t["specular"], np.float64)
    m = np.clip(1.0 - cos_d, 0.0, 1.0) ** 5
    spec = ggx_ndf(cos_h, alpha) * smith_g1(ci, alpha) * smith_g1(co, alpha) / (4 * ci * co)
    base = spec[..., None] * (f0 + (1.0 - f0) * m[..., None])
    diffuse = np.asarray(t["diffuse"], np.float64) / np.pi
    if t["retro"]:
        fd90 = 0.5 + 2.0 * t["roughness"] * cos_d**2
        burley = (1 + (fd90 - 1) * (1 - ci) ** 5) * (1 + (fd90 - 1) * (1 - co) ** 5)
        diffuse = diffuse * burley[..., None]
    rho = base + diffuse
    if t["coat"] > 0:
        ac = t["coat_roughness"] ** 2
        fc = dielectric_fresnel(cos_d, t["coat_ior"])
        coat = ggx_ndf(cos_h, ac) * smith_g1(ci, ac) * smith_g1(co, ac) / (4 * ci * co) * fc
        # what lies under the coat is seen through it twice
        through = (1.0 - t["coat"] * dielectric_fresnel(ci, t["coat_ior"])) * (
            1.0 - t["coat"] * dielectric_fresnel(co, t["coat_ior"])
        )
        rho = rho * through[..., None] + (t["coat"] * coat)[..., None]
    return np.where(above[..., None], np.nan_to_num(rho), 0.0)


def synthetic_merl(seed: int = 0, preset: str | None = None, **truth) -> tuple[MerlBrdf, dict]:
    """A measured-like MERL table and the parameters it was made from.

    Parameters
    ----------
    seed : seed of the noise and the holes (the table is deterministic for a seed).
    preset : a name of :data:`SYNTHETIC_MATERIALS` to start from.
    **truth : generator parameters overriding the preset and :data:`DEFAULTS`: ``diffuse``,
        ``specular`` (GGX F0), ``roughness``, ``coat`` (0..1), ``coat_roughness``,
        ``coat_ior``, ``retro`` (Burley grazing retro-reflection), ``noise`` (relative, log-
        normal sigma), ``holes`` (fraction of random unmeasured bins), ``grazing_deg`` (bins
        with theta_i or theta_o beyond it are unmeasured).

    Returns
    -------
    (table, truth) with ``truth`` the complete parameter dict used.
    """
    if preset is not None:
        if preset not in SYNTHETIC_MATERIALS:
            from ..errors import ParameterValueError, choices

            raise ParameterValueError(
                f"unknown synthetic material {preset!r}; valid: {choices(SYNTHETIC_MATERIALS)}"
            )
        truth = {**SYNTHETIC_MATERIALS[preset], **truth}
    t = {**DEFAULTS, **truth}
    wi, wo = bin_directions()
    rho = two_lobe_rho(t, wi, wo)
    rng = np.random.default_rng(seed)
    if t["noise"] > 0:
        rho = rho * np.exp(rng.normal(0.0, t["noise"], size=(N_BINS, 1)))
    cos_limit = np.cos(np.radians(t["grazing_deg"]))
    valid = (wi[:, 2] > cos_limit) & (wo[:, 2] > cos_limit)
    if t["holes"] > 0:
        valid &= rng.random(N_BINS) >= t["holes"]
    return MerlBrdf.from_values(rho, valid), t
