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

import threading
from collections.abc import Callable

import numpy as np

from .._array_cache import derived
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


# -- one pass over a table, and the errors over it (numpy) --------------------------------
#
# The fit path loads no numba: a one-shot ``usdbrdf fit`` would pay numba's import and the set-up
# of its CPU target (about 0.9 s) for two passes that numpy does as fast (the error sums faster:
# its log1p is vectorised). The geometry of a sampling is computed once per process and shared
# by every table with the same direction arrays (every MERL table), as the edit kernels' is.

_GEOMETRY: dict = {}  # (id(wi), id(wo), id(weights), cos_cut) -> (wi, wo, weights, idx, geo)
_GEOMETRY_SIZE = 2
_GEOMETRY_LOCK = threading.Lock()  # (fits may run on threads: a library build, the editor)


def _rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` along the first axis, gathered along the layout's contiguous axis (a
    channel-major table's (N, 3) view gathers 3x faster by channel)."""
    if a.ndim == 2 and not a.flags.c_contiguous and a.T.flags.c_contiguous:
        return np.take(a.T, idx, axis=1).T
    return np.take(a, idx, axis=0)


#: The cosine of ``fit()``'s default cut-off (80 degrees), computed as ``problem._prepare`` does:
#: the sampling of constant directions at it is kept in the array cache (other cut-offs are
#: computed per process, so that the cache does not grow with every value a user tries).
CACHED_CUT = float(np.cos(np.radians(80.0)))


def _sampling(wi: np.ndarray, wo: np.ndarray, weights: np.ndarray, cos_cut: float):
    """(idx, geo (4, n)): the samples inside the cut-off with a positive weight and their
    geometry (cos_i, cos_o, cos_h, cos_d), cached by the arrays' identity (read-only)."""
    key = (id(wi), id(wo), id(weights), cos_cut)
    with _GEOMETRY_LOCK:
        hit = _GEOMETRY.get(key)
    if hit is not None and hit[0] is wi and hit[1] is wo and hit[2] is weights:
        return hit[3], hit[4]
    # a MERL table's bins are constants of the array cache: so is their geometry
    idx, geo = derived(f"fit-sampling@{cos_cut!r}", (wi, wo, weights),
                       lambda: _sampling_arrays(wi, wo, weights, cos_cut),
                       keep=cos_cut == CACHED_CUT)
    with _GEOMETRY_LOCK:
        while len(_GEOMETRY) >= _GEOMETRY_SIZE:
            _GEOMETRY.pop(next(iter(_GEOMETRY)), None)
        _GEOMETRY[key] = (wi, wo, weights, idx, geo)
    return idx, geo


def _sampling_arrays(wi, wo, weights, cos_cut: float) -> tuple[np.ndarray, np.ndarray]:
    zi, zo = wi[:, 2], wo[:, 2]
    keep = zi >= cos_cut  # (NaN: out)
    keep &= zo >= cos_cut
    keep &= zi > 0.0
    keep &= zo > 0.0
    keep &= weights > 0.0
    idx = np.flatnonzero(keep)
    # cos_d = sqrt(max((1 + wi.wo) / 2, 1e-300)), cos_h = (cos_i + cos_o) / (2 cos_d), gathered
    # column by column into the rows of geo with one temporary: a one-shot process pays for
    # every fresh page it touches
    geo = np.empty((4, idx.size))
    ci, co, ch, cd = geo
    tmp = np.empty(idx.size)
    np.take(zi, idx, out=ci, mode="clip")
    np.take(zo, idx, out=co, mode="clip")
    np.multiply(np.take(wi[:, 0], idx, out=cd, mode="clip"),
                np.take(wo[:, 0], idx, out=tmp, mode="clip"), out=cd)
    cd += np.multiply(np.take(wi[:, 1], idx, out=ch, mode="clip"),
                      np.take(wo[:, 1], idx, out=tmp, mode="clip"), out=ch)
    cd += np.multiply(ci, co, out=ch)
    cd += 1.0
    cd *= 0.5
    np.sqrt(np.maximum(cd, 1e-300, out=cd), out=cd)
    np.divide(np.add(ci, co, out=ch), np.multiply(cd, 2.0, out=tmp), out=ch)
    np.clip(ch, -1.0, 1.0, out=ch)
    np.minimum(cd, 1.0, out=cd)
    return idx, geo


def prepare(wi, wo, weights, valid, coefficients, factors, cos_cut):
    """One pass over a table: indices inside the cut-off with a measured channel and positive
    weight, their geometry (cos_i, cos_o, cos_h, cos_d) (4, n), rho_m clamped at 0 (n, 3) and
    the raw weight where each channel is measured (n, 3).

    ``cos_d = sqrt(max((1 + wi.wo) / 2, 1e-300))`` clipped to 1 and ``cos_h = (cos_i + cos_o)
    / (2 cos_d)`` clipped to [-1, 1]; a channel counts where it is ``valid`` and ``c / s`` is
    finite. The geometry (and ``idx`` where every such sample is measured) is shared,
    read-only, by every table of the same sampling."""
    n = wi.shape[0]
    weights = np.asarray(weights, np.float64)
    gidx, ggeo = _sampling(wi, wo, weights, float(cos_cut))
    valid = np.broadcast_to(np.asarray(valid, np.bool_), (n, 3))
    measured = (valid[:, 0] | valid[:, 1] | valid[:, 2])[gidx]
    if measured.all():
        idx, geo = gidx, ggeo
    else:
        idx, geo = gidx[measured], ggeo[:, measured]
    c = _rows(np.asarray(coefficients, np.float64), idx)
    f = np.asarray(factors, np.float64)
    if f.ndim == 2 and f.shape[0] == n and n != 1:
        f = _rows(np.broadcast_to(f, (n, f.shape[1])), idx)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        y = np.divide(c, f, out=c)
    ok = _rows(valid, idx)
    ok &= np.isfinite(y)
    np.maximum(y, 0.0, out=y)
    if not ok.all():
        np.copyto(y, 0.0, where=~ok)
    w = np.multiply(ok, weights[idx][:, None])
    return idx, geo, y, w


#: Rows per block of :func:`error_sums`: its temporaries stay in cache and are reused (a
#: full-size temporary is a fresh allocation of tens of MB per operation).
ERROR_BLOCK = 32768


def error_sums(basis, offset, x, y, w, ci, co):
    """(sum w (ln(1 + ci rho) - ln(1 + ci y))^2, sum w ci co (rho - y)^2) with
    rho = basis @ x + offset, in blocks of :data:`ERROR_BLOCK` samples."""
    n = y.shape[0]
    x = np.asarray(x, np.float64)
    offset = offset[:, None] if offset.ndim == 1 else offset
    cc = ci * co
    size = min(n, ERROR_BLOCK)
    rho, t, d = np.empty((size, 3)), np.empty((size, 3)), np.empty((size, 3))
    log_sum = l2_sum = 0.0
    for lo in range(0, n, ERROR_BLOCK):
        hi = min(n, lo + ERROR_BLOCK)
        if hi - lo < size:
            rho, t, d = rho[: hi - lo], t[: hi - lo], d[: hi - lo]
        yb, wb, cb = y[lo:hi], w[lo:hi], ci[lo:hi, None]
        b = basis[lo:hi]
        np.add(offset[lo:hi], b[:, :1] * x[0], out=rho)  # (no BLAS call: K is 1 to 3)
        for k in range(1, x.shape[0]):
            rho += b[:, k : k + 1] * x[k]
        np.subtract(rho, yb, out=d)
        np.multiply(d, d, out=t)
        t *= wb
        l2_sum += float(cc[lo:hi] @ t.sum(axis=1))
        rho *= cb
        np.log1p(rho, out=rho)
        np.multiply(cb, yb, out=d)
        np.log1p(d, out=d)
        rho -= d
        np.multiply(rho, rho, out=t)
        t *= wb
        log_sum += float(t.sum())
    return log_sum, l2_sum
