"""numba kernels of the differential edit (imported by :mod:`brdf_usd.edit` on first use).

Each kernel fuses one edit into a single pass over the channel-major (3, N) arrays an
:class:`~brdf_usd.edit.Editor` caches, with the same formulas as the numpy path of
:mod:`brdf_usd.edit` (which the tests compare them against):

- the *linear* kernels edit the model's linear (colour) parameters only:
  ``u = c + s * sum_k basis_k dx_k``, for every model;
- the *GGX* kernels evaluate GGX at the edited parameters from cached per-sample geometry
  (``sin^2 theta_h`` from the half vector, so narrow lobes do not suffer the cancellation of
  ``1 - cos^2``) and apply ``u = (c - s rho_fit) + s rho_edit``.

Every kernel is a serial ``*_range`` function over samples ``[start, stop)`` (cached on disk);
the parallel drivers split the samples into chunks over threads (``prange``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .models import ggx as _ggx

_CHUNK = 1 << 15
_INV_PI = 1.0 / math.pi


# -- linear (colour-only) edits ---------------------------------------------------------------
#
# Layout: c, valid, resid, out are (3, N) C-contiguous; s is (3, M) with M = 1 (factors per
# channel, as MERL) or M = N. Loops run channel by channel inside chunks of samples, branch-free
# in the inner loop, so LLVM vectorises them.


@njit(cache=True, nogil=True)
def _lin_apply_range(start, stop, c, s, valid, basis, dx, resid, neg, b, out):
    K = basis.shape[0]
    per_channel = s.shape[1] == 1
    for ch in range(3):
        cc, vv, rr, oo, ss = c[ch], valid[ch], resid[ch], out[ch], s[ch]
        s0 = ss[0]
        dxc = dx[:, ch].copy()
        for n in range(start, stop):
            d = 0.0
            for k in range(K):
                d += basis[k, n] * dxc[k]
            cv = cc[n]
            sd = (s0 if per_channel else ss[n]) * d
            r = max(cv + sd, min(cv, 0.0) if neg else 0.0)
            if b > 0.0:
                r = (1.0 - b) * r + b * ((cv - rr[n]) + sd)
            oo[n] = r if vv[n] else cv


@njit(cache=True, nogil=True)
def _lin_removed_range(start, stop, c, s, valid, basis, dx, neg, W):
    K = basis.shape[0]
    per_channel = s.shape[1] == 1
    tot = 0.0
    for ch in range(3):
        cc, vv, ss = c[ch], valid[ch], s[ch]
        s0 = ss[0]
        dxc = dx[:, ch].copy()
        for n in range(start, stop):
            d = 0.0
            for k in range(K):
                d += basis[k, n] * dxc[k]
            cv = cc[n]
            sv = s0 if per_channel else ss[n]
            g = (min(cv, 0.0) if neg else 0.0) - (cv + sv * d)
            tot += (W[n] * max(g, 0.0) / sv) if vv[n] else 0.0
    return tot


@njit(cache=True, parallel=True)
def _lin_apply_par(c, s, valid, basis, dx, resid, neg, b, out):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    for j in prange(chunks):
        _lin_apply_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), c, s, valid, basis, dx, resid,
                         neg, b, out)


@njit(cache=True, parallel=True)
def _lin_removed_par(c, s, valid, basis, dx, neg, W):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    part = np.zeros(chunks)
    for j in prange(chunks):
        part[j] = _lin_removed_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), c, s, valid, basis,
                                     dx, neg, W)
    return part.sum()


# -- GGX edits --------------------------------------------------------------------------------
#
# geo rows: sin^2 h, cos^2 h, cos_i, cos_o, Schlick weight w, 1/(4 cos_i cos_o), diffuse 1/pi
# (the last two 0 below the horizon). Per chunk: t1 = k (1 - w), t2 = k w, then per channel
# rho = dif kd + t1 f0 + t2.

_BLOCK = 1024


@njit(cache=True, nogil=True)
def _ggx_terms(lo, hi, geo, a2, t1, t2):
    for n in range(lo, hi):
        sin2h, cos2h, ci, co = geo[0, n], geo[1, n], geo[2, n], geo[3, n]
        t = sin2h + a2 * cos2h
        d = a2 / (math.pi * t * t)
        gi = 2.0 * ci / (ci + math.sqrt(a2 + (1.0 - a2) * ci * ci))
        go = 2.0 * co / (co + math.sqrt(a2 + (1.0 - a2) * co * co))
        k = d * gi * go * geo[5, n]
        w = geo[4, n]
        t1[n - lo] = k * (1.0 - w)
        t2[n - lo] = k * w


@njit(cache=True, nogil=True)
def _ggx_apply_range(start, stop, geo, kd, f0, a2, c, s, valid, resid, neg, b, out):
    per_channel = s.shape[1] == 1
    t1 = np.empty(_BLOCK, geo.dtype)
    t2 = np.empty(_BLOCK, geo.dtype)
    dif = geo[6]
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        _ggx_terms(lo, hi, geo, a2, t1, t2)
        for ch in range(3):
            cc, vv, rr, oo, ss = c[ch], valid[ch], resid[ch], out[ch], s[ch]
            s0, kdc, f0c = ss[0], kd[ch], f0[ch]
            for n in range(lo, hi):
                rho = dif[n] * kdc + t1[n - lo] * f0c + t2[n - lo]
                par = (s0 if per_channel else ss[n]) * rho
                cv = cc[n]
                r = max(rr[n] + par, min(cv, 0.0) if neg else 0.0)
                if b > 0.0:
                    r = (1.0 - b) * r + b * par
                oo[n] = r if vv[n] else cv


@njit(cache=True, nogil=True)
def _ggx_removed_range(start, stop, geo, kd, f0, a2, c, s, valid, resid, neg, W):
    per_channel = s.shape[1] == 1
    t1 = np.empty(_BLOCK, geo.dtype)
    t2 = np.empty(_BLOCK, geo.dtype)
    dif = geo[6]
    tot = 0.0
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        _ggx_terms(lo, hi, geo, a2, t1, t2)
        for ch in range(3):
            cc, vv, rr, ss = c[ch], valid[ch], resid[ch], s[ch]
            s0, kdc, f0c = ss[0], kd[ch], f0[ch]
            for n in range(lo, hi):
                rho = dif[n] * kdc + t1[n - lo] * f0c + t2[n - lo]
                sv = s0 if per_channel else ss[n]
                g = (min(cc[n], 0.0) if neg else 0.0) - (rr[n] + sv * rho)
                tot += (W[n] * max(g, 0.0) / sv) if vv[n] else 0.0
    return tot


@njit(cache=True, parallel=True)
def _ggx_apply_par(geo, kd, f0, a2, c, s, valid, resid, neg, b, out):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    for j in prange(chunks):
        _ggx_apply_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), geo, kd, f0, a2, c, s, valid,
                         resid, neg, b, out)


@njit(cache=True, parallel=True)
def _ggx_removed_par(geo, kd, f0, a2, c, s, valid, resid, neg, W):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    part = np.zeros(chunks)
    for j in prange(chunks):
        part[j] = _ggx_removed_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), geo, kd, f0, a2, c,
                                     s, valid, resid, neg, W)
    return part.sum()


def ggx_geometry(wi: np.ndarray, wo: np.ndarray, dtype=np.float64) -> np.ndarray:
    """(7, N) per-sample rows: sin^2 h, cos^2 h, cos_i, cos_o, Schlick weight, 1/(4 cos_i cos_o)
    (0 below the horizon) and the diffuse factor 1/pi (0 below the horizon)."""
    from .models.base import local_frame, schlick_weight

    cos_i, cos_o, h, cos_h, cos_d, above = local_frame(wi, wo)
    geo = np.empty((7, cos_i.shape[0]), np.float64)
    geo[0] = h[..., 0] ** 2 + h[..., 1] ** 2
    geo[1] = cos_h**2
    geo[2] = np.clip(cos_i, 0.0, 1.0)
    geo[3] = np.clip(cos_o, 0.0, 1.0)
    geo[4] = schlick_weight(cos_d)
    with np.errstate(divide="ignore", invalid="ignore"):
        geo[5] = np.where(above, 1.0 / (4.0 * cos_i * cos_o), 0.0)
    geo[6] = np.where(above, _INV_PI, 0.0)
    geo = np.nan_to_num(geo, nan=0.0, posinf=0.0)
    return np.ascontiguousarray(geo, dtype=dtype)


# -- the editor's fast path -------------------------------------------------------------------


class FastPath:
    """Kernels bound to one editor's model; methods return None where no kernel applies."""

    def __init__(self, model, wi, wo, dtype=np.float64):
        self.ggx = ggx_geometry(wi, wo, dtype) if model.rho is _ggx._rho else None

    @staticmethod
    def _args(ed):
        return ed._c, ed._s_compact, ed._valid

    def _ggx_params(self, p):
        kd = np.asarray(p["diffuse"], np.float64)
        f0 = np.asarray(p["specular"], np.float64)
        a2 = float(p["roughness"]) ** 4
        return kd, f0, a2

    def removed(self, ed, p, dx) -> float | None:
        c, s, valid = self._args(ed)
        neg = ed._has_negative
        if dx is not None:
            if ed.parallel:
                return float(_lin_removed_par(c, s, valid, ed._basis, dx, neg, ed._W))
            return float(_lin_removed_range(0, c.shape[1], c, s, valid, ed._basis, dx, neg,
                                            ed._W))
        if self.ggx is not None:
            kd, f0, a2 = self._ggx_params(p)
            if ed.parallel:
                return float(_ggx_removed_par(self.ggx, kd, f0, a2, c, s, valid, ed._resid, neg,
                                              ed._W))
            return float(_ggx_removed_range(0, c.shape[1], self.ggx, kd, f0, a2, c, s, valid,
                                            ed._resid, neg, ed._W))
        return None

    def apply(self, ed, p, dx, b: float) -> np.ndarray | None:
        c, s, valid = self._args(ed)
        neg = ed._has_negative
        if dx is None and self.ggx is None:
            return None
        out = np.empty_like(c)
        if dx is not None:
            if ed.parallel:
                _lin_apply_par(c, s, valid, ed._basis, dx, ed._resid, neg, b, out)
            else:
                _lin_apply_range(0, c.shape[1], c, s, valid, ed._basis, dx, ed._resid, neg, b,
                                 out)
            return out
        kd, f0, a2 = self._ggx_params(p)
        if ed.parallel:
            _ggx_apply_par(self.ggx, kd, f0, a2, c, s, valid, ed._resid, neg, b, out)
        else:
            _ggx_apply_range(0, c.shape[1], self.ggx, kd, f0, a2, c, s, valid, ed._resid, neg, b,
                             out)
        return out


def fast_model(model, wi, wo, dtype=np.float64) -> FastPath:
    """The kernels for one model at the given sample directions."""
    return FastPath(model, wi, wo, dtype)
