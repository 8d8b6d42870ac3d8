"""Analytic linear bases and their derivatives for the fit solver (private).

Each kernel takes checked parameters, the precomputed geometry ``(cos_i, cos_o, cos_h, cos_d)``
of samples above the horizon, and ``deriv``; it returns ``(basis (n, K), offset (n,) or (n, 3))``
and, with ``deriv``, also ``d basis / d theta (n, K, S)`` and ``d offset / d theta (n, S)`` or
``(n, 3, S)`` for the model's scalar parameters theta in spec order. They restate the model
formulas of :mod:`brdf_usd.models` on precomputed geometry (the fit evaluates them dozens of
times on the same samples); tests check them against ``Model.linear_basis`` and against finite
differences.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..models.ashikhmin_shirley import DIFFUSE_NORM as AS_DIFFUSE_NORM
from ..models.base import schlick_weight

INV_PI = 1.0 / np.pi


def ggx(p, geometry, deriv: bool = False):
    """GGX + Lambert (brdf_usd.models.ggx): basis [1/pi, k (1 - F_w)], offset k F_w."""
    cos_i, cos_o, cos_h, cos_d = geometry
    r = float(p["roughness"])
    a = r * r
    a2 = a * a
    c2 = cos_h * cos_h
    t = c2 * (a2 - 1.0) + 1.0
    si = np.sqrt(a2 + (1.0 - a2) * cos_i * cos_i)
    so = np.sqrt(a2 + (1.0 - a2) * cos_o * cos_o)
    # D G1(i) G1(o) / (4 cos_i cos_o) with G1(c) = 2c / (c + s): the cosines cancel.
    k = (a2 * INV_PI) / (t * t * (cos_i + si) * (cos_o + so))
    w = schlick_weight(cos_d)
    basis = np.empty((k.size, 2))
    basis[:, 0] = INV_PI
    basis[:, 1] = k * (1.0 - w)
    offset = k * w
    if not deriv:
        return basis, offset
    # d ln k / d a2, then chain with d a2 / d r = 4 r^3.
    dlnk = (
        1.0 / a2
        - 2.0 * c2 / t
        - (1.0 - cos_i * cos_i) / (2.0 * si * (cos_i + si))
        - (1.0 - cos_o * cos_o) / (2.0 * so * (cos_o + so))
    )
    dk = k * dlnk * (4.0 * a * r)
    dbasis = np.zeros((k.size, 2, 1))
    dbasis[:, 1, 0] = dk * (1.0 - w)
    return basis, offset, dbasis, (dk * w)[:, None]


def ashikhmin_shirley(p, geometry, deriv: bool = False):
    """Ashikhmin-Shirley (brdf_usd.models.ashikhmin_shirley): basis [K1, K2 (1 - F_w)],
    offset K2 F_w, with K2 = (n + 1) / (8 pi) cos_h^n / (cos_d max(cos_i, cos_o))."""
    cos_i, cos_o, cos_h, cos_d = geometry
    n = float(p["exponent"])
    k1 = AS_DIFFUSE_NORM * (1.0 - (1.0 - 0.5 * cos_i) ** 5) * (1.0 - (1.0 - 0.5 * cos_o) ** 5)
    ch = np.clip(cos_h, 1e-300, 1.0)
    with np.errstate(under="ignore"):
        k2 = (n + 1.0) / (8.0 * np.pi) * ch**n / (cos_d * np.maximum(cos_i, cos_o))
    w = schlick_weight(cos_d)
    basis = np.empty((k1.size, 2))
    basis[:, 0] = k1
    basis[:, 1] = k2 * (1.0 - w)
    offset = k2 * w
    if not deriv:
        return basis, offset
    dk2 = k2 * (1.0 / (n + 1.0) + np.log(ch))
    dbasis = np.zeros((k1.size, 2, 1))
    dbasis[:, 1, 0] = dk2 * (1.0 - w)
    return basis, offset, dbasis, (dk2 * w)[:, None]


def abc(p, geometry, deriv: bool = False):
    """ABC (brdf_usd.models.abc): basis [1/pi, F D' G / (pi cos_i cos_o)], no offset, with
    D' = (1 + B (1 - cos_h))^-C and the unpolarized dielectric Fresnel F of ``ior``."""
    cos_i, cos_o, cos_h, cos_d = geometry
    B, C, ior = float(p["B"]), float(p["C"]), float(p["ior"])
    one_minus = np.clip(1.0 - cos_h, 0.0, 1.0)
    q = 1.0 + B * one_minus
    d = q**-C
    g_mask = np.minimum(1.0, 2.0 * cos_h * np.minimum(cos_i, cos_o) / cos_d)
    c = np.clip(cos_d, 0.0, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.sqrt(ior * ior - 1.0 + c * c)
        a = (g - c) / (g + c)
        num = c * (g + c) - 1.0
        den = c * (g - c) + 1.0
        b = num / den
        f = np.nan_to_num(0.5 * a * a * (1.0 + b * b), nan=0.0)
    shape = d * g_mask * INV_PI / (cos_i * cos_o)
    k = f * shape
    basis = np.empty((k.size, 2))
    basis[:, 0] = INV_PI
    basis[:, 1] = k
    offset = np.zeros(k.size)
    if not deriv:
        return basis, offset
    with np.errstate(invalid="ignore", divide="ignore"):
        dadg = 2.0 * c / (g + c) ** 2
        dbdg = 2.0 * c * (1.0 - c * c) / (den * den)
        dfdg = a * (1.0 + b * b) * dadg + a * a * b * dbdg
        dfdior = np.nan_to_num(dfdg * ior / g, nan=0.0, posinf=0.0, neginf=0.0)
    dbasis = np.zeros((k.size, 2, 3))
    dbasis[:, 1, 0] = k * (-C * one_minus / q)
    dbasis[:, 1, 1] = k * (-np.log(q))
    dbasis[:, 1, 2] = dfdior * shape
    return basis, offset, dbasis, np.zeros((k.size, 3))


#: Kernels by model name.
KERNELS: dict[str, Callable] = {"ggx": ggx, "ashikhmin_shirley": ashikhmin_shirley, "abc": abc}


# -- fused one-pass kernels over full tables (numba, compiled on first use) ----------------

_JIT: dict = {}


def _jit():
    """Compile (or load from numba's cache) the fused kernels; numba is imported only here."""
    if _JIT:
        return _JIT
    import numba

    @numba.njit(cache=True, nogil=True)
    def prepare(wi, wo, weights, valid, coefficients, factors, cos_cut):
        n = wi.shape[0]
        keep = np.zeros(n, np.bool_)
        count = 0
        for k in range(n):
            zi, zo = wi[k, 2], wo[k, 2]
            if zi >= cos_cut and zo >= cos_cut and zi > 0.0 and zo > 0.0 and weights[k] > 0.0:
                if valid[k, 0] or valid[k, 1] or valid[k, 2]:
                    keep[k] = True
                    count += 1
        idx = np.empty(count, np.int64)
        geo = np.empty((4, count))
        y = np.zeros((count, 3))
        w = np.zeros((count, 3))
        j = 0
        for k in range(n):
            if not keep[k]:
                continue
            idx[j] = k
            ci, co = wi[k, 2], wo[k, 2]
            dot = wi[k, 0] * wo[k, 0] + wi[k, 1] * wo[k, 1] + wi[k, 2] * wo[k, 2]
            cd = np.sqrt(max(0.5 * (1.0 + dot), 1e-300))
            ch = min(max((ci + co) / (2.0 * cd), -1.0), 1.0)
            geo[0, j], geo[1, j], geo[2, j], geo[3, j] = ci, co, ch, min(cd, 1.0)
            for c in range(3):
                if valid[k, c]:
                    v = coefficients[k, c] / factors[k, c]
                    if np.isfinite(v):
                        y[j, c] = max(v, 0.0)
                        w[j, c] = weights[k]
            j += 1
        return idx, geo, y, w

    @numba.njit(cache=True, nogil=True)
    def error_sums(basis, offset, x, y, w, ci, co):
        n, kk = basis.shape
        log_sum = 0.0
        l2_sum = 0.0
        for j in range(n):
            for c in range(3):
                wc = w[j, c]
                if wc == 0.0:
                    continue
                rho = offset[j, c]
                for k in range(kk):
                    rho += basis[j, k] * x[k, c]
                d = rho - y[j, c]
                l2_sum += wc * ci[j] * co[j] * d * d
                r = np.log1p(ci[j] * rho) - np.log1p(ci[j] * y[j, c])
                log_sum += wc * r * r
        return log_sum, l2_sum

    _JIT.update(prepare=prepare, error_sums=error_sums)
    return _JIT


def prepare(wi, wo, weights, valid, coefficients, factors, cos_cut):
    """One pass over a table: indices inside the cut-off with a measured channel and positive
    weight, their geometry (cos_i, cos_o, cos_h, cos_d) (4, n), rho_m clamped at 0 (n, 3) and
    the raw weight where each channel is measured (n, 3)."""
    n = wi.shape[0]
    valid = np.broadcast_to(np.asarray(valid, np.bool_), (n, 3))
    factors = np.broadcast_to(np.asarray(factors, np.float64), (n, 3))
    return _jit()["prepare"](wi, wo, weights, valid, np.asarray(coefficients, np.float64),
                             factors, float(cos_cut))


def error_sums(basis, offset, x, y, w, ci, co):
    """(sum w (ln(1 + ci rho) - ln(1 + ci y))^2, sum w ci co (rho - y)^2) with
    rho = basis @ x + offset, fused in one pass."""
    offset = np.broadcast_to(offset[:, None] if offset.ndim == 1 else offset, y.shape)
    return _jit()["error_sums"](basis, offset, np.ascontiguousarray(x, np.float64), y, w, ci, co)
