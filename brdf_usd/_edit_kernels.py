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
from functools import cached_property

import numpy as np
from numba import njit, prange

from .models import ggx as _ggx

_CHUNK = 1 << 15  # samples per thread task (parallel drivers)
_BLOCK = 1024  # samples per block inside a task (temporaries stay in L1)
# Reassociation and reciprocal approximations only: NaN and inf keep their IEEE meaning.
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
_INV_PI = 1.0 / math.pi


# -- linear (colour-only) edits ---------------------------------------------------------------
#
# Layout: c, valid, resid, out are (3, N) C-contiguous; s is (3, M) with M = 1 (factors per
# channel, as MERL) or M = N. Loops run channel by channel inside chunks of samples, branch-free
# in the inner loop, so LLVM vectorises them.


@njit(cache=True, nogil=True, error_model="numpy")
def _scale(d, ss, per_channel, m):
    """d[:m] *= s (one factor per channel, or one per sample)."""
    if per_channel:
        s0 = ss[0]
        for i in range(m):
            d[i] *= s0
    else:
        for i in range(m):
            d[i] *= ss[i]


@njit(cache=True, nogil=True, error_model="numpy")
def _finish(cc, rr, vv, sd, par, neg, b, oo):
    """One channel of one block: u = rr + sd, d = max(u, floor), out = valid ? (1 - b) d + b par
    : c, with floor = min(c, 0) if ``neg`` else 0. The common case (no negatives, no blend) has
    its own branch-free loop, which LLVM vectorises."""
    m = cc.shape[0]
    if not neg and b == 0.0:
        for i in range(m):
            cv = cc[i]
            r = max(rr[i] + sd[i], 0.0)
            oo[i] = r if vv[i] else cv
    else:
        for i in range(m):
            cv = cc[i]
            r = max(rr[i] + sd[i], min(cv, 0.0) if neg else 0.0)
            if b > 0.0:
                r = (1.0 - b) * r + b * par[i]
            oo[i] = r if vv[i] else cv


@njit(cache=True, nogil=True, error_model="numpy")
def _removed(cc, rr, vv, sd, ss, per_channel, neg, ww):
    """One channel of one block: sum of W max(0, floor - (rr + sd)) / s over measured samples."""
    m = cc.shape[0]
    acc = 0.0
    if per_channel:
        for i in range(m):
            g = (min(cc[i], 0.0) if neg else 0.0) - (rr[i] + sd[i])
            acc += ww[i] * max(g, 0.0) if vv[i] else 0.0
        return acc / ss[0]
    for i in range(m):
        g = (min(cc[i], 0.0) if neg else 0.0) - (rr[i] + sd[i])
        acc += ww[i] * max(g, 0.0) / ss[i] if vv[i] else 0.0
    return acc


@njit(cache=True, nogil=True, error_model="numpy")
def _lin_delta(basis, dx, ch, lo, hi, d):
    """d[:m] = sum_k basis[k] dx[k, ch] over one block."""
    m = hi - lo
    d[:m] = 0.0
    for k in range(basis.shape[0]):
        bk = basis[k, lo:hi]
        x = dx[k, ch]
        for i in range(m):
            d[i] += bk[i] * x


@njit(cache=True, nogil=True, error_model="numpy")
def _lin_apply_range(start, stop, c, s, valid, basis, dx, resid, neg, b, out):
    per_channel = s.shape[1] == 1
    sd = np.empty(_BLOCK)
    par = np.empty(_BLOCK)
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        m = hi - lo
        for ch in range(3):
            cc, vv, oo = c[ch, lo:hi], valid[ch, lo:hi], out[ch, lo:hi]
            ss = s[ch, 0:1] if per_channel else s[ch, lo:hi]
            _lin_delta(basis, dx, ch, lo, hi, sd)
            _scale(sd, ss, per_channel, m)
            if b > 0.0:  # s rho_edit = s rho_fit + s d_rho = (c - resid) + s d_rho
                rr = resid[ch, lo:hi]
                for i in range(m):
                    par[i] = (cc[i] - rr[i]) + sd[i]
            _finish(cc, cc, vv, sd[:m], par[:m], neg, b, oo)


@njit(cache=True, nogil=True, error_model="numpy")
def _lin_removed_range(start, stop, c, s, valid, basis, dx, neg, W):
    per_channel = s.shape[1] == 1
    sd = np.empty(_BLOCK)
    tot = 0.0
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        m = hi - lo
        for ch in range(3):
            cc, vv = c[ch, lo:hi], valid[ch, lo:hi]
            ss = s[ch, 0:1] if per_channel else s[ch, lo:hi]
            _lin_delta(basis, dx, ch, lo, hi, sd)
            _scale(sd, ss, per_channel, m)
            tot += _removed(cc, cc, vv, sd[:m], ss, per_channel, neg, W[lo:hi])
    return tot


@njit(cache=True, parallel=True, error_model="numpy")
def _lin_apply_par(c, s, valid, basis, dx, resid, neg, b, out):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    for j in prange(chunks):
        _lin_apply_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), c, s, valid, basis, dx, resid,
                         neg, b, out)


@njit(cache=True, parallel=True, error_model="numpy")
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
# geo rows: sin^2 h, cos^2 h, cos_i, cos_o, Schlick weight w, above (1 or 0), diffuse factor
# (1/pi or 0). With S_v = sqrt(a2 + (1 - a2) cos_v^2), G1(v) / (2 cos_v) = 1 / (cos_v + S_v), so
# D G1(wi) G1(wo) / (4 cos_i cos_o) = a2 / (pi t^2 (cos_i + S_i)(cos_o + S_o)) with
# t = sin^2 h + a2 cos^2 h: one division and no 1/cos at grazing angles. Per block of samples:
# t1 = k (1 - w), t2 = k w, then per channel rho = dif kd + t1 f0 + t2.


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _ggx_terms(lo, hi, geo, a2, t1, t2):
    s2, c2, gci, gco = geo[0, lo:hi], geo[1, lo:hi], geo[2, lo:hi], geo[3, lo:hi]
    gw, above = geo[4, lo:hi], geo[5, lo:hi]
    b = 1.0 - a2
    num = a2 / math.pi
    for i in range(s2.shape[0]):
        ci = gci[i]
        co = gco[i]
        t = s2[i] + a2 * c2[i]
        k = above[i] * num / (t * t * (ci + math.sqrt(a2 + b * ci * ci))
                              * (co + math.sqrt(a2 + b * co * co)))
        w = gw[i]
        t1[i] = k * (1.0 - w)
        t2[i] = k * w


@njit(cache=True, nogil=True, error_model="numpy")
def _ggx_rho(dif, t1, t2, kdc, f0c, m, rho):
    for i in range(m):
        rho[i] = dif[i] * kdc + t1[i] * f0c + t2[i]


@njit(cache=True, nogil=True, error_model="numpy")
def _ggx_apply_range(start, stop, geo, kd, f0, a2, c, s, valid, resid, neg, b, out):
    per_channel = s.shape[1] == 1
    t1 = np.empty(_BLOCK)
    t2 = np.empty(_BLOCK)
    par = np.empty(_BLOCK)
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        m = hi - lo
        _ggx_terms(lo, hi, geo, a2, t1, t2)
        dif = geo[6, lo:hi]
        for ch in range(3):
            cc, vv, rr, oo = c[ch, lo:hi], valid[ch, lo:hi], resid[ch, lo:hi], out[ch, lo:hi]
            ss = s[ch, 0:1] if per_channel else s[ch, lo:hi]
            _ggx_rho(dif, t1, t2, kd[ch], f0[ch], m, par)
            _scale(par, ss, per_channel, m)  # s rho_edit; u = resid + s rho_edit
            _finish(cc, rr, vv, par[:m], par[:m], neg, b, oo)


@njit(cache=True, nogil=True, error_model="numpy")
def _ggx_removed_range(start, stop, geo, kd, f0, a2, c, s, valid, resid, neg, W):
    per_channel = s.shape[1] == 1
    t1 = np.empty(_BLOCK)
    t2 = np.empty(_BLOCK)
    par = np.empty(_BLOCK)
    tot = 0.0
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        m = hi - lo
        _ggx_terms(lo, hi, geo, a2, t1, t2)
        dif = geo[6, lo:hi]
        for ch in range(3):
            cc, vv, rr = c[ch, lo:hi], valid[ch, lo:hi], resid[ch, lo:hi]
            ss = s[ch, 0:1] if per_channel else s[ch, lo:hi]
            _ggx_rho(dif, t1, t2, kd[ch], f0[ch], m, par)
            _scale(par, ss, per_channel, m)
            tot += _removed(cc, rr, vv, par[:m], ss, per_channel, neg, W[lo:hi])
    return tot


@njit(cache=True, parallel=True, error_model="numpy")
def _ggx_apply_par(geo, kd, f0, a2, c, s, valid, resid, neg, b, out):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    for j in prange(chunks):
        _ggx_apply_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), geo, kd, f0, a2, c, s, valid,
                         resid, neg, b, out)


@njit(cache=True, parallel=True, error_model="numpy")
def _ggx_removed_par(geo, kd, f0, a2, c, s, valid, resid, neg, W):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    part = np.zeros(chunks)
    for j in prange(chunks):
        part[j] = _ggx_removed_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), geo, kd, f0, a2, c,
                                     s, valid, resid, neg, W)
    return part.sum()


def ggx_geometry(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """(7, N) per-sample rows: sin^2 h, cos^2 h, cos_i, cos_o, Schlick weight, above-horizon
    (1 or 0) and the diffuse factor (1/pi or 0)."""
    from .models.base import local_frame, schlick_weight

    cos_i, cos_o, h, cos_h, cos_d, above = local_frame(wi, wo)
    geo = np.empty((7, cos_i.shape[0]), np.float64)
    geo[0] = h[..., 0] ** 2 + h[..., 1] ** 2
    geo[1] = cos_h**2
    geo[2] = np.clip(cos_i, 0.0, 1.0)
    geo[3] = np.clip(cos_o, 0.0, 1.0)
    geo[4] = schlick_weight(cos_d)
    geo[5] = above
    geo[6] = np.where(above, _INV_PI, 0.0)
    geo = np.nan_to_num(geo, nan=0.0, posinf=0.0)
    return np.ascontiguousarray(geo)


# -- the editor's fast path -------------------------------------------------------------------


class FastPath:
    """Kernels bound to one editor's model; methods return None where no kernel applies."""

    def __init__(self, model, wi, wo):
        self._is_ggx = model.rho is _ggx._rho
        self._wi, self._wo = wi, wo

    def prepare(self) -> None:
        _ = self.ggx

    @cached_property
    def ggx(self) -> np.ndarray | None:
        """The GGX kernels' per-sample geometry (computed on first use), None for other models."""
        return ggx_geometry(self._wi, self._wo) if self._is_ggx else None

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

    def apply(self, ed, p, dx, b: float, out: np.ndarray | None = None) -> np.ndarray | None:
        """The edited (3, N) coefficients, written into ``out`` when given."""
        c, s, valid = self._args(ed)
        neg = ed._has_negative
        if dx is None and self.ggx is None:
            return None
        if out is None:
            out = np.empty_like(c)
        if dx is not None:
            resid = ed._resid if b > 0.0 else c  # the residual only enters the blend
            if ed.parallel:
                _lin_apply_par(c, s, valid, ed._basis, dx, resid, neg, b, out)
            else:
                _lin_apply_range(0, c.shape[1], c, s, valid, ed._basis, dx, resid, neg, b, out)
            return out
        kd, f0, a2 = self._ggx_params(p)
        if ed.parallel:
            _ggx_apply_par(self.ggx, kd, f0, a2, c, s, valid, ed._resid, neg, b, out)
        else:
            _ggx_apply_range(0, c.shape[1], self.ggx, kd, f0, a2, c, s, valid, ed._resid, neg, b,
                             out)
        return out


def fast_model(model, wi, wo) -> FastPath:
    """The kernels for one model at the given sample directions."""
    return FastPath(model, wi, wo)
