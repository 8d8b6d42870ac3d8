"""Ashikhmin-Shirley (2000) isotropic BRDF with its coupled, energy-conserving diffuse term.

rho = rho_s + rho_d with nu = nv = n (``exponent``), h = normalize(wi + wo), k = wi:

- rho_s = (n + 1) / (8 pi) * cos_h^n / ((h . k) max(cos_i, cos_o)) * F(h . k),
  F = Rs + (1 - Rs)(1 - h . k)^5 (Schlick) with Rs = ``specular`` (RGB);
- rho_d = 28 Rd / (23 pi) (1 - Rs) (1 - (1 - cos_i / 2)^5) (1 - (1 - cos_o / 2)^5),
  Rd = ``diffuse`` (RGB).

Linear structure (variable projection): per channel
``rho = Rd (1 - Rs) K1 + Rs K2 (1 - w) + K2 w`` with K1 the diffuse shape, K2 the specular
shape and w the Schlick weight, so the linear unknowns are ``x = [Rd (1 - Rs), Rs]`` (2, 3).

Both directions above the horizon give finite values, either one at or below it gives 0; a
direction with a non-finite component gives NaN in every channel.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .base import Model, Parameter, Params, Value, finite_mask, local_frame, schlick_weight
from .lambert import DIFFUSE

PARAMETERS = (
    DIFFUSE,
    Parameter(
        "specular", "colour", (0.0, 1.0), (0.04, 0.04, 0.04), "perceptual",
        "Fresnel reflectance at normal incidence Rs (linear RGB, Schlick)",
    ),
    Parameter(
        "exponent", "scalar", (1.0, 1e5), 100.0, "log",
        "Phong-like lobe exponent n (nu = nv); larger is sharper",
    ),
)

#: Normalization of the coupled diffuse term, 28 / (23 pi).
DIFFUSE_NORM = 28.0 / (23.0 * np.pi)
#: Below this, 1 - Rs is taken as 0 and ``from_linear`` keeps the diffuse colour it was given.
_EPS = 1e-12


def _finite(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """True where both directions have only finite components, broadcast."""
    return np.isfinite(wi).all(axis=-1) & np.isfinite(wo).all(axis=-1)


def _terms(p, wi, wo):
    """(K1 diffuse shape, K2 specular shape, Schlick weight w, finite mask), broadcast (...)."""
    cos_i, cos_o, _, cos_h, cos_d, above = local_frame(wi, wo)
    n = float(p["exponent"])
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ci = np.clip(cos_i, 0.0, 1.0)
        co = np.clip(cos_o, 0.0, 1.0)
        k1 = DIFFUSE_NORM * (1.0 - (1.0 - 0.5 * ci) ** 5) * (1.0 - (1.0 - 0.5 * co) ** 5)
        k2 = (n + 1.0) / (8.0 * np.pi) * np.clip(cos_h, 0.0, 1.0) ** n
        k2 = k2 / (cos_d * np.maximum(cos_i, cos_o))
    k1 = np.where(above, k1, 0.0)
    k2 = np.nan_to_num(np.where(above, k2, 0.0), nan=0.0, posinf=0.0)
    w = np.where(above, schlick_weight(np.nan_to_num(cos_d, nan=1.0)), 0.0)
    return k1, k2, w, finite_mask(wi, wo)


def _rho(p, wi, wo):
    k1, k2, w, finite = _terms(p, wi, wo)
    rd = np.asarray(p["diffuse"], np.float64)
    rs = np.asarray(p["specular"], np.float64)
    w = w[..., None]
    out = k1[..., None] * (rd * (1.0 - rs)) + k2[..., None] * (rs + (1.0 - rs) * w)
    return np.where(finite[..., None], out, np.nan)


def _basis(p, wi, wo):
    k1, k2, w, finite = _terms(p, wi, wo)
    basis = np.stack([k1, k2 * (1.0 - w)], axis=-1)
    return np.where(finite[..., None], basis, np.nan), np.where(finite, k2 * w, np.nan)


def _to_linear(params: Mapping[str, Value]) -> np.ndarray:
    rd = np.broadcast_to(np.asarray(params["diffuse"], np.float64), 3)
    rs = np.broadcast_to(np.asarray(params["specular"], np.float64), 3)
    return np.array([rd * (1.0 - rs), rs])


def _from_linear(params: Mapping[str, Value], x: np.ndarray) -> Params:
    """(diffuse, specular) from ``x = [Rd (1 - Rs), Rs]``.

    Where ``1 - Rs`` vanishes the diffuse term has no effect, and the diffuse colour of
    ``params`` is kept for that channel (so ``from_linear(p, to_linear(p))`` returns ``p``).
    """
    x = np.asarray(x, np.float64).reshape(2, 3)
    rs = x[1]
    keep = np.broadcast_to(np.asarray(params.get("diffuse", DIFFUSE.default), np.float64), 3)
    denom = 1.0 - rs
    ok = np.abs(denom) > _EPS
    rd = np.where(ok, x[0] / np.where(ok, denom, 1.0), keep)
    out = dict(params)
    out["diffuse"] = tuple(float(v) for v in rd)
    out["specular"] = tuple(float(v) for v in rs)
    return out


MODEL = Model(
    "ashikhmin_shirley", PARAMETERS, _rho, _basis, _to_linear, _from_linear,
    doc="Ashikhmin-Shirley 2000, isotropic, with its coupled diffuse term",
    kernel="ashikhmin_shirley",
    linear_rows=(((1.0, 1.0), 1.0),),  # Rd <= 1: Rd (1 - Rs) + Rs <= 1
)
