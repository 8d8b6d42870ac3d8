"""Lambertian diffuse: rho = diffuse / pi."""

from __future__ import annotations

import numpy as np

from .base import INV_PI, Model, Parameter, finite_mask, identity_linear

DIFFUSE = Parameter(
    "diffuse", "colour", (0.0, 1.0), (0.5, 0.5, 0.5), "perceptual", "diffuse albedo (linear RGB)"
)


def lambert(diffuse, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """diffuse / pi where both directions are above the horizon, else 0; NaN if not finite."""
    above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    out = np.where(above[..., None], np.asarray(diffuse, np.float64) * INV_PI, 0.0)
    return np.where(finite_mask(wi, wo)[..., None], out, np.nan)


def _rho(p, wi, wo):
    return lambert(p["diffuse"], wi, wo)


def _basis(p, wi, wo):
    above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    return np.where(above, INV_PI, 0.0)[..., None], np.zeros(above.shape)


MODEL = Model(
    "lambert", (DIFFUSE,), _rho, _basis, *identity_linear(("diffuse",)), doc="Lambertian diffuse"
)
