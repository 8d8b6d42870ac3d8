"""The lobe kernels' per-sample geometry rows, computed by numpy (private).

The rows are what the models' numpy formulas compute at each direction pair, in the local frame
of :func:`~brdf_usd.models.base.local_frame` (h = (wi + wo) / |wi + wo|, cos_d = wi . h, above
= cos_i > 0 and cos_o > 0); non-finite values become 0 as the kernels expect, except where a row
says otherwise. They are computed once per sampling (a MERL table's bins: once per machine, as
constants of :mod:`brdf_usd._array_cache`), so numpy does it here: numba kernels for them cost a
first use a third of a second of compiling for a pass that then rarely runs.
"""

from __future__ import annotations

import numpy as np

from ._numba import INV_PI
from .base import local_frame, schlick_weight

_DBL_MAX = np.finfo(np.float64).max


def _pairs(wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(wi, np.float64).reshape(-1, 3), np.asarray(wo, np.float64).reshape(-1, 3)


def _finite(x: np.ndarray) -> np.ndarray:
    """NaN and +inf to 0, -inf to the most negative double (np.nan_to_num with nan=posinf=0)."""
    return np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=-_DBL_MAX)


def _frame(wi, wo):
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return local_frame(wi, wo)


def ggx_geometry(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """(7, N) rows of the GGX kernels: 1/pi or 0, sin^2 h, cos^2 h, cos_i, cos_o (clipped to
    [0, 1]), Schlick weight, above the horizon (1 or 0)."""
    wi, wo = _pairs(wi, wo)
    cos_i, cos_o, h, cos_h, cos_d, above = _frame(wi, wo)
    geo = np.empty((7, wi.shape[0]))
    with np.errstate(invalid="ignore", over="ignore"):
        geo[0] = np.where(above, INV_PI, 0.0)
        geo[1] = _finite(h[:, 0] ** 2 + h[:, 1] ** 2)
        geo[2] = _finite(cos_h ** 2)
        geo[3] = _finite(np.clip(cos_i, 0.0, 1.0))
        geo[4] = _finite(np.clip(cos_o, 0.0, 1.0))
        geo[5] = _finite(schlick_weight(cos_d))
        geo[6] = above
    return geo


def abc_geometry(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """(4, N) rows of the ABC kernels: 1/pi, 1 - cos_h, G / (pi cos_i cos_o) and wi.h, with the
    factors 0 below the horizon (G = min(1, 2 cos_h min(cos_i, cos_o) / cos_d))."""
    wi, wo = _pairs(wi, wo)
    cos_i, cos_o, _, cos_h, cos_d, above = _frame(wi, wo)
    geo = np.empty((4, wi.shape[0]))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ch = np.clip(cos_h, 0.0, 1.0)
        g = np.minimum(1.0, 2.0 * ch * np.minimum(cos_i, cos_o) / cos_d)
        geo[0] = np.where(above, INV_PI, 0.0)
        geo[1] = _finite(1.0 - ch)
        geo[2] = np.where(above, _finite(g * INV_PI / (cos_i * cos_o)), 0.0)
        geo[3] = _finite(np.clip(cos_d, 0.0, 1.0))
    return geo


def as_geometry(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """(4, N) rows of the Ashikhmin-Shirley kernels: K1, ln cos_h, 1 / (cos_d max(cos_i, cos_o))
    and the Schlick weight, all 0 (ln: the most negative double) below the horizon."""
    from .ashikhmin_shirley import DIFFUSE_NORM

    wi, wo = _pairs(wi, wo)
    cos_i, cos_o, _, cos_h, cos_d, above = _frame(wi, wo)
    geo = np.empty((4, wi.shape[0]))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ci, co = np.clip(cos_i, 0.0, 1.0), np.clip(cos_o, 0.0, 1.0)
        k1 = DIFFUSE_NORM * (1.0 - (1.0 - 0.5 * ci) ** 5.0) * (1.0 - (1.0 - 0.5 * co) ** 5.0)
        geo[0] = np.where(above & (k1 == k1), k1, 0.0)  # ci, co in [0, 1]: k1 is finite
        # ln cos_h in [-inf, 0]; the most negative double where it is -inf or undefined or the
        # sample is below the horizon: exp(n x) is then 0 for every exponent n >= 1
        ln = np.log(np.clip(cos_h, 0.0, 1.0))
        geo[1] = np.where(above & (ln > -np.inf), ln, -_DBL_MAX)
        inv = 1.0 / (cos_d * np.maximum(cos_i, cos_o))
        geo[2] = np.where(above & (np.abs(inv) < np.inf), inv, 0.0)
        geo[3] = np.where(above, schlick_weight(np.where(cos_d != cos_d, 1.0, cos_d)), 0.0)
    return geo
