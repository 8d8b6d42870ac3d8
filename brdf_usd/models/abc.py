"""ABC microfacet BRDF (Löw, Kronander, Ynnerman and Unger 2012).

rho = kD / pi + F(wi . h) D(h) G / (pi cos_i cos_o) with

- D = A / (1 + B (1 - cos_h))^C, ``A`` an RGB scale, ``B`` (lobe sharpness) and ``C`` (tail
  falloff) scalars;
- G = min(1, 2 cos_h cos_i / (wi . h), 2 cos_h cos_o / (wo . h)) (Cook-Torrance);
- F the unpolarized dielectric Fresnel reflectance of index ``ior`` at wi . h:
  with c = wi . h and g = sqrt(ior^2 - 1 + c^2),
  F = (g - c)^2 / (2 (g + c)^2) (1 + ((c (g + c) - 1) / (c (g - c) + 1))^2).

This is the paper's parameterization (the ``pi`` in the specular denominator, A outside the
power), so its published MERL fits evaluate as published: e.g. gold-metallic-paint is
``diffuse (0.009164, 0.005649, 0.000424), A (1.68563, 1.147257, 0.418757), B 53.738525,
C 1.51173, ior 9.031934``. The bounds hold every published MERL fit (A up to ~5.7e3, B from ~11 to
~8.1e6, C from ~0.02 to ~2.7, ior up to 100).

Linear structure: ``rho = kD / pi + A * F D' G / (pi cos_i cos_o)`` with D' = D / A, so the
linear unknowns are ``x = [kD, A]`` (2, 3) and there is no offset.

Both directions above the horizon give finite values, either one at or below it gives 0; a
direction with a non-finite component gives NaN in every channel.
"""

from __future__ import annotations

import numpy as np

from .base import (
    INV_PI,
    Model,
    Parameter,
    dielectric_fresnel,
    finite_mask,
    identity_linear,
    local_frame,
)
from .lambert import DIFFUSE

PARAMETERS = (
    DIFFUSE,
    Parameter(
        "A", "colour", (0.0, 1e5), (1.0, 1.0, 1.0), "perceptual",
        "specular scale A of D = A / (1 + B (1 - cos_h))^C (linear RGB)",
    ),
    Parameter(
        "B", "scalar", (1e-2, 1e8), 100.0, "log",
        "lobe sharpness B of D = A / (1 + B (1 - cos_h))^C; larger is sharper",
    ),
    Parameter(
        "C", "scalar", (0.01, 10.0), 1.5, "log",
        "tail falloff C of D = A / (1 + B (1 - cos_h))^C; smaller gives longer tails",
    ),
    Parameter(
        "ior", "scalar", (1.0, 100.0), 1.5, "log",
        "index of refraction of the unpolarized dielectric Fresnel term",
    ),
)


def _specular_shape(p, wi, wo):
    """(F D' G / (pi cos_i cos_o) on the upper hemisphere, above mask, finite mask)."""
    cos_i, cos_o, _, cos_h, cos_d, above = local_frame(wi, wo)
    b, c = float(p["B"]), float(p["C"])
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ch = np.clip(cos_h, 0.0, 1.0)
        d = (1.0 + b * (1.0 - ch)) ** -c
        g = np.minimum(1.0, 2.0 * ch * np.minimum(cos_i, cos_o) / cos_d)
        k = dielectric_fresnel(cos_d, float(p["ior"])) * d * g * INV_PI / (cos_i * cos_o)
    k = np.nan_to_num(np.where(above, k, 0.0), nan=0.0, posinf=0.0)
    return k, above, finite_mask(wi, wo)


def _rho(p, wi, wo):
    k, above, finite = _specular_shape(p, wi, wo)
    diffuse = np.asarray(p["diffuse"], np.float64) * INV_PI
    out = np.where(above[..., None], diffuse, 0.0) + k[..., None] * np.asarray(p["A"], np.float64)
    return np.where(finite[..., None], out, np.nan)


def _basis(p, wi, wo):
    k, above, finite = _specular_shape(p, wi, wo)
    basis = np.stack([np.where(above, INV_PI, 0.0), k], axis=-1)
    return np.where(finite[..., None], basis, np.nan), np.where(finite, 0.0, np.nan)


MODEL = Model(
    "abc", PARAMETERS, _rho, _basis, *identity_linear(("diffuse", "A")),
    doc="ABC microfacet model (Löw et al. 2012), the paper's parameterization",
    kernel="abc",
)
