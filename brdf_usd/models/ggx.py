"""GGX microfacet specular (Walter et al. 2007) plus Lambert diffuse.

rho = diffuse / pi + F(wi.h) D(h) G1(wi) G1(wo) / (4 cos_i cos_o), with alpha = roughness^2,
D = alpha^2 / (pi (cos_h^2 (alpha^2 - 1) + 1)^2), the separable Smith masking
G1(v) = 2 cos_v / (cos_v + sqrt(alpha^2 + (1 - alpha^2) cos_v^2)) and Schlick's Fresnel
F = F0 + (1 - F0)(1 - wi.h)^5 with F0 = ``specular`` (RGB).
"""

from __future__ import annotations

import numpy as np

from .base import (
    INV_PI,
    Model,
    Parameter,
    finite_mask,
    identity_linear,
    local_frame,
    schlick_weight,
)
from .lambert import DIFFUSE

PARAMETERS = (
    DIFFUSE,
    Parameter(
        "specular", "colour", (0.0, 1.0), (0.04, 0.04, 0.04), "perceptual",
        "Fresnel reflectance at normal incidence F0 (linear RGB)",
    ),
    Parameter(
        "roughness", "scalar", (0.01, 1.0), 0.3, "log",
        "perceptual roughness; alpha = roughness^2",
    ),
)


def ggx_ndf(cos_h: np.ndarray, alpha) -> np.ndarray:
    """GGX normal distribution D(h) in 1/sr."""
    a2 = alpha * alpha
    t = cos_h * cos_h * (a2 - 1.0) + 1.0
    return a2 / (np.pi * t * t)


def smith_g1(cos_v: np.ndarray, alpha) -> np.ndarray:
    """Separable Smith masking G1 for GGX."""
    a2 = alpha * alpha
    c = np.clip(cos_v, 0.0, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return 2.0 * c / (c + np.sqrt(a2 + (1.0 - a2) * c * c))


def _specular_terms(p, wi, wo):
    """(D G / (4 cos_i cos_o) on the upper hemisphere, Schlick weight, above mask)."""
    cos_i, cos_o, _, cos_h, cos_d, above = local_frame(wi, wo)
    alpha = p["roughness"] ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        k = ggx_ndf(cos_h, alpha) * smith_g1(cos_i, alpha) * smith_g1(cos_o, alpha)
        k = k / (4.0 * cos_i * cos_o)
    k = np.where(above, k, 0.0)
    return np.nan_to_num(k, nan=0.0, posinf=0.0), schlick_weight(cos_d), above


def _rho(p, wi, wo):
    k, w, above = _specular_terms(p, wi, wo)
    f0 = np.asarray(p["specular"], np.float64)
    diffuse = np.where(above[..., None], np.asarray(p["diffuse"], np.float64) * INV_PI, 0.0)
    out = diffuse + k[..., None] * (f0 + (1.0 - f0) * w[..., None])
    return np.where(finite_mask(wi, wo)[..., None], out, np.nan)


def _basis(p, wi, wo):
    k, w, above = _specular_terms(p, wi, wo)
    basis = np.stack([np.where(above, INV_PI, 0.0), k * (1.0 - w)], axis=-1)
    return basis, k * w


MODEL = Model(
    "ggx", PARAMETERS, _rho, _basis, *identity_linear(("diffuse", "specular")),
    doc="GGX microfacet specular (Walter et al. 2007) + Lambert diffuse",
    kernel="ggx",
)
