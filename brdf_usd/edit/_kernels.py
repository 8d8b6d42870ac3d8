"""numba kernels of the differential edit (imported by :mod:`brdf_usd.edit` on first use).

Each kernel fuses one edit into a single pass over the channel-major (3, N) arrays an
:class:`~brdf_usd.edit.EditSession` caches, with the same formulas as the numpy path of
:mod:`brdf_usd.edit` (which the tests compare them against):

- the *linear* kernels edit the model's linear (colour) parameters only:
  ``u = c + s * sum_k basis_k dx_k``, for every model;
- the *lobe* kernels evaluate GGX, Ashikhmin-Shirley or ABC at the edited parameters from
  cached per-sample geometry and apply ``u = (c - s rho_fit) + s rho_edit``; any other model
  uses the numpy path for edits of its nonlinear parameters.

Every kernel is a serial ``*_range`` function over samples ``[start, stop)`` (cached on disk);
the parallel drivers split the samples into chunks over threads (``prange``).

A lobe kernel is chosen by the identity of the model's ``rho`` function, so it only runs for the
exact formula it restates; ``tests/test_edit.py`` checks every registered model's kernels against
``Model.evaluate``. Profiling notes: the passes are memory-bound (a colour edit into a reused
buffer moves less memory than one copy of the table, as it touches measured samples only; a GGX
edit costs about three copies); the numpy error model is what lets LLVM vectorise
the loops (Python's raises on division by zero), and blocks of 1024 samples keep the per-sample
shapes in L1 while the three channels are written.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
from numba import njit, prange

from .._parallel import LOCK
from ._transfer_kernels import auto_one, ratio_one, transfer_one
from .transfer import ADDITIVE, RATIO

_CHUNK = 1 << 15  # samples per thread task (parallel drivers)
_PAR_LOCK = LOCK  # one parallel launch at a time (brdf_usd._parallel)
# Tables smaller than this run serially: waking the threads costs more than the pass.
_PAR_MIN = 4 * _CHUNK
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


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _removed(cc, rr, vv, sd, ss, per_channel, neg, ww):
    """One channel of one block: sum of W max(0, floor - (rr + sd)) / s over measured samples
    (reassociated, so the sum vectorises)."""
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


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _finish_t(kind, cc, ff, ee, vv, ss, per_channel, eps, tau, b, oo):
    """One channel of one block under a ratio or auto transfer (:mod:`brdf_usd.edit.transfer`):
    out = valid ? (1 - b) T(c, f, e) + b e : c, with f = s rho_fit, e = s rho_edit. One loop
    per transfer and factor layout, so that LLVM vectorises each."""
    m = cc.shape[0]
    tau2 = tau * tau
    if per_channel:
        se = ss[0] * eps
        if kind == RATIO:
            for i in range(m):
                oo[i] = ratio_one(cc[i], ff[i], ee[i], se) if vv[i] else cc[i]
        else:
            for i in range(m):
                oo[i] = auto_one(cc[i], ff[i], ee[i], se, tau2) if vv[i] else cc[i]
    else:
        for i in range(m):
            r = transfer_one(kind, cc[i], ff[i], ee[i], ss[i] * eps, tau)
            oo[i] = r if vv[i] else cc[i]
    if b > 0.0:
        for i in range(m):
            if vv[i]:
                oo[i] = (1.0 - b) * oo[i] + b * ee[i]


@njit(cache=True, nogil=True, error_model="numpy")
def _lost_t(kind, cc, ff, ee, vv, ss, per_channel, eps, tau, ww):
    """One channel of one block: sum of W |T(c, f, e) - (c + e - f)| / s over measured samples,
    what a ratio or auto transfer changes of the residual (the clamp's share for additive)."""
    acc = 0.0
    for i in range(cc.shape[0]):
        if vv[i]:
            si = ss[0] if per_channel else ss[i]
            cv = cc[i]
            t = transfer_one(kind, cv, ff[i], ee[i], si * eps, tau)
            acc += ww[i] * abs(t - (cv + (ee[i] - ff[i]))) / si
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
def _lin_apply_range(start, stop, c, s, valid, basis, dx, resid, neg, b, out, kind, eps, tau):
    per_channel = s.shape[1] == 1
    sd = np.empty(_BLOCK)
    par = np.empty(_BLOCK)
    fit = np.empty(_BLOCK)
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        m = hi - lo
        for ch in range(3):
            cc, vv, oo = c[ch, lo:hi], valid[ch, lo:hi], out[ch, lo:hi]
            ss = s[ch, 0:1] if per_channel else s[ch, lo:hi]
            _lin_delta(basis, dx, ch, lo, hi, sd)
            _scale(sd, ss, per_channel, m)
            if b > 0.0 or kind != ADDITIVE:  # s rho_edit = (c - resid) + s d_rho
                rr = resid[ch, lo:hi]
                for i in range(m):
                    fit[i] = cc[i] - rr[i]
                    par[i] = fit[i] + sd[i]
            if kind == ADDITIVE:
                _finish(cc, cc, vv, sd[:m], par[:m], neg, b, oo)
            else:
                _finish_t(kind, cc, fit[:m], par[:m], vv, ss, per_channel, eps[ch], tau, b, oo)


@njit(cache=True, nogil=True, error_model="numpy")
def _lin_removed_range(start, stop, c, s, valid, basis, dx, neg, W, resid, kind, eps, tau):
    per_channel = s.shape[1] == 1
    sd = np.empty(_BLOCK)
    par = np.empty(_BLOCK)
    fit = np.empty(_BLOCK)
    tot = 0.0
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        m = hi - lo
        for ch in range(3):
            cc, vv = c[ch, lo:hi], valid[ch, lo:hi]
            ss = s[ch, 0:1] if per_channel else s[ch, lo:hi]
            _lin_delta(basis, dx, ch, lo, hi, sd)
            _scale(sd, ss, per_channel, m)
            if kind == ADDITIVE:
                tot += _removed(cc, cc, vv, sd[:m], ss, per_channel, neg, W[lo:hi])
            else:
                rr = resid[ch, lo:hi]
                for i in range(m):
                    fit[i] = cc[i] - rr[i]
                    par[i] = fit[i] + sd[i]
                tot += _lost_t(kind, cc, fit[:m], par[:m], vv, ss, per_channel, eps[ch], tau,
                               W[lo:hi])
    return tot


@njit(cache=True, parallel=True, error_model="numpy")
def _lin_apply_par(c, s, valid, basis, dx, resid, neg, b, out, kind, eps, tau):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    for j in prange(chunks):
        _lin_apply_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), c, s, valid, basis, dx, resid,
                         neg, b, out, kind, eps, tau)


@njit(cache=True, parallel=True, error_model="numpy")
def _lin_removed_par(c, s, valid, basis, dx, neg, W, resid, kind, eps, tau):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    part = np.zeros(chunks)
    for j in prange(chunks):
        part[j] = _lin_removed_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), c, s, valid, basis,
                                     dx, neg, W, resid, kind, eps, tau)
    return part.sum()


# -- colour-only edits without a mask (the streaming pass) --------------------------------------
#
# When every channel of a sample shares its validity and the factors are per channel (MERL), the
# pass needs no mask: it walks the runs of measured samples, with the basis packed to those
# samples, and writes out = max(c + s sum_k basis_k dx_k, min(c, 0)) (the floor min(c, 0) is the
# documented clamp). Unmeasured coefficients never change, so a buffer that already holds them
# (an earlier result of the same editor) is only written where measured: a MERL table is a quarter
# unmeasured, and this pass moves less memory than a copy of the table. Samples are visited in
# order and each sample's basis is read once for its three channels (a pass per channel re-read
# the basis and measured 1.7x slower than a copy).


def measured_runs(valid: np.ndarray) -> np.ndarray:
    """(R, 3) int64 rows ``start, stop, offset``: the runs of True in ``valid`` (N,) and where
    each starts among the measured samples."""
    edges = np.diff(np.concatenate(([0], valid.astype(np.int8), [0])))
    start, stop = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    offset = np.cumsum(stop - start) - (stop - start)
    return np.stack([start, stop, offset], axis=1).astype(np.int64)


def run_groups(runs: np.ndarray, size: int = _CHUNK) -> np.ndarray:
    """Run indices ``g[0] = 0 < ... < g[-1] = R`` splitting the runs into groups of about
    ``size`` samples (the parallel tasks)."""
    if len(runs) == 0:  # one empty group (which still fills a new buffer)
        return np.zeros(2, np.int64)
    ends = runs[:, 2] + runs[:, 1] - runs[:, 0]  # measured samples up to the end of each run
    cuts = np.searchsorted(ends, np.arange(size, ends[-1], size), side="left") + 1
    return np.unique(np.concatenate(([0], cuts, [len(runs)]))).astype(np.int64)


@njit(cache=True, nogil=True, error_model="numpy")
def _lin_runs_range(r0, r1, runs, c, s, basis, dx, fill, out):
    # fill: also copy c into the unmeasured gaps before each run (and after the last one)
    n = c.shape[1]
    if fill:
        for r in range(r0, r1 + 1 if r1 == runs.shape[0] else r1):
            gap0 = runs[r - 1, 1] if r > 0 else 0
            gap1 = runs[r, 0] if r < runs.shape[0] else n
            for ch in range(3):
                for i in range(gap0, gap1):
                    out[ch, i] = c[ch, i]
    k = basis.shape[0]
    d = np.empty((k, 3))
    for j in range(k):
        for ch in range(3):
            d[j, ch] = dx[j, ch] * s[ch, 0]
    d00, d01, d02 = d[0, 0], d[0, 1], d[0, 2]
    for r in range(r0, r1):
        lo, hi, off = runs[r, 0], runs[r, 1], runs[r, 2] - runs[r, 0]
        if k == 2:
            d10, d11, d12 = d[1, 0], d[1, 1], d[1, 2]
            for i in range(lo, hi):
                b0 = basis[0, off + i]
                b1 = basis[1, off + i]
                x = c[0, i]
                out[0, i] = max(x + b0 * d00 + b1 * d10, min(x, 0.0))
                x = c[1, i]
                out[1, i] = max(x + b0 * d01 + b1 * d11, min(x, 0.0))
                x = c[2, i]
                out[2, i] = max(x + b0 * d02 + b1 * d12, min(x, 0.0))
        else:
            for i in range(lo, hi):
                for ch in range(3):
                    x = c[ch, i]
                    u = x
                    for j in range(k):
                        u += basis[j, off + i] * d[j, ch]
                    out[ch, i] = max(u, min(x, 0.0))


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _lin_runs_t_range(r0, r1, runs, c, s, basis, offset, xf, dx, fill, out, kind, eps, tau):
    # The same walk under a ratio or auto transfer: the fitted and edited model values are
    # rebuilt per sample from the packed basis and offset (rho = basis x + offset), which moves
    # one double per sample more than the additive pass instead of a whole fitted table.
    n = c.shape[1]
    if fill:
        for r in range(r0, r1 + 1 if r1 == runs.shape[0] else r1):
            gap0 = runs[r - 1, 1] if r > 0 else 0
            gap1 = runs[r, 0] if r < runs.shape[0] else n
            for ch in range(3):
                for i in range(gap0, gap1):
                    out[ch, i] = c[ch, i]
    k = basis.shape[0]
    xs = np.empty((k, 3))
    ds = np.empty((k, 3))
    se = np.empty(3)
    for ch in range(3):
        se[ch] = s[ch, 0] * eps[ch]
        for j in range(k):
            xs[j, ch] = xf[j, ch] * s[ch, 0]
            ds[j, ch] = dx[j, ch] * s[ch, 0]
    tau2 = tau * tau
    for r in range(r0, r1):
        lo, hi, off = runs[r, 0], runs[r, 1], runs[r, 2] - runs[r, 0]
        if k == 2:
            # GGX, Ashikhmin-Shirley, ABC: compute-bound (a division per value), so channel by
            # channel over the run, contiguous loops that LLVM vectorises
            b0 = basis[0, off + lo:off + hi]
            b1 = basis[1, off + lo:off + hi]
            o = offset[off + lo:off + hi]
            for ch in range(3):
                sc = s[ch, 0]
                x0, x1, d0, d1 = xs[0, ch], xs[1, ch], ds[0, ch], ds[1, ch]
                ec = se[ch]
                cc = c[ch, lo:hi]
                oo = out[ch, lo:hi]
                if kind == RATIO:
                    for i in range(hi - lo):
                        f = o[i] * sc + b0[i] * x0 + b1[i] * x1
                        oo[i] = ratio_one(cc[i], f, f + b0[i] * d0 + b1[i] * d1, ec)
                else:
                    for i in range(hi - lo):
                        f = o[i] * sc + b0[i] * x0 + b1[i] * x1
                        oo[i] = auto_one(cc[i], f, f + b0[i] * d0 + b1[i] * d1, ec, tau2)
            continue
        for i in range(lo, hi):
            o = offset[off + i]
            for ch in range(3):
                f = o * s[ch, 0]
                d = 0.0
                for j in range(k):
                    bj = basis[j, off + i]
                    f += bj * xs[j, ch]
                    d += bj * ds[j, ch]
                if kind == RATIO:
                    out[ch, i] = ratio_one(c[ch, i], f, f + d, se[ch])
                else:
                    out[ch, i] = auto_one(c[ch, i], f, f + d, se[ch], tau2)


@njit(cache=True, parallel=True, error_model="numpy")
def _lin_runs_t_par(groups, runs, c, s, basis, offset, xf, dx, fill, out, kind, eps, tau):
    for g in prange(groups.shape[0] - 1):
        _lin_runs_t_range(groups[g], groups[g + 1], runs, c, s, basis, offset, xf, dx, fill, out,
                          kind, eps, tau)


@njit(cache=True, parallel=True, error_model="numpy")
def _lin_runs_par(groups, runs, c, s, basis, dx, fill, out):
    for g in prange(groups.shape[0] - 1):
        _lin_runs_range(groups[g], groups[g + 1], runs, c, s, basis, dx, fill, out)


# -- full edits of lobe models (GGX, Ashikhmin-Shirley, ABC) -----------------------------------
#
# Both models are, per channel, rho = dif kd + t1 f0 + t2 with per-sample shapes: ``dif`` the
# diffuse shape (geo row 0, independent of the parameters), and t1 = k (1 - w), t2 = k w from the
# specular shape k and the Schlick weight w, recomputed per block at the edited nonlinear
# parameter q. GGX (kind 0): kd = diffuse, f0 = specular, q = alpha^2 = roughness^4, rows
# 1/pi or 0, sin^2 h, cos^2 h, cos_i, cos_o, w, above; with S_v = sqrt(q + (1 - q) cos_v^2),
# G1(v) / (2 cos_v) = 1 / (cos_v + S_v), so D G1(wi) G1(wo) / (4 cos_i cos_o)
# = q / (pi t^2 (cos_i + S_i)(cos_o + S_o)), t = sin^2 h + q cos^2 h: one division, no 1/cos
# at grazing angles and no 1 - cos^2 cancellation for narrow lobes. Ashikhmin-Shirley (kind 1):
# kd = Rd (1 - Rs), f0 = Rs, q = n, rows K1 (the coupled diffuse shape), ln cos_h,
# 1 / (cos_d max(cos_i, cos_o)), w; k = (n + 1) / (8 pi) exp(n ln cos_h) / (cos_d max(...)).
# ABC (kind 2): kd = diffuse, f0 = A, q = (B, C, ior), rows 1/pi or 0, 1 - cos_h,
# G / (pi cos_i cos_o), wi.h; t1 = k = F(wi.h; ior) (1 + B (1 - cos_h))^-C G / (pi cos_i cos_o),
# t2 = 0.

GGX, ASHIKHMIN_SHIRLEY, ABC = 0, 1, 2


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _ggx_terms(lo, hi, geo, q, t1, t2):
    a2 = q[0]
    s2, c2, gci, gco = geo[1, lo:hi], geo[2, lo:hi], geo[3, lo:hi], geo[4, lo:hi]
    gw, above = geo[5, lo:hi], geo[6, lo:hi]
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


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _as_terms(lo, hi, geo, q, t1, t2):
    n = q[0]
    logch, inv, gw = geo[1, lo:hi], geo[2, lo:hi], geo[3, lo:hi]
    norm = (n + 1.0) / (8.0 * math.pi)
    for i in range(logch.shape[0]):
        k = norm * math.exp(n * logch[i]) * inv[i]
        w = gw[i]
        t1[i] = k * (1.0 - w)
        t2[i] = k * w


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _abc_terms(lo, hi, geo, q, t1, t2):
    b, c, ior = q[0], q[1], q[2]
    omc, gfac, cd = geo[1, lo:hi], geo[2, lo:hi], geo[3, lo:hi]
    e2 = ior * ior - 1.0
    for i in range(omc.shape[0]):
        x = cd[i]
        g = math.sqrt(e2 + x * x)
        a = (g - x) / (g + x)
        r = (x * (g + x) - 1.0) / (x * (g - x) + 1.0)
        f = 0.5 * a * a * (1.0 + r * r)
        if f != f:  # ior = 1 and wi.h = 0: 0/0, no index contrast, no reflection
            f = 0.0
        t1[i] = f * math.exp(-c * math.log1p(b * omc[i])) * gfac[i]
        t2[i] = 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def _terms(kind, lo, hi, geo, q, t1, t2):
    if kind == GGX:
        _ggx_terms(lo, hi, geo, q, t1, t2)
    elif kind == ASHIKHMIN_SHIRLEY:
        _as_terms(lo, hi, geo, q, t1, t2)
    else:
        _abc_terms(lo, hi, geo, q, t1, t2)


@njit(cache=True, nogil=True, error_model="numpy")
def _lobe_rho(dif, t1, t2, kdc, f0c, m, rho):
    for i in range(m):
        rho[i] = dif[i] * kdc + t1[i] * f0c + t2[i]


@njit(cache=True, nogil=True, error_model="numpy")
def _lobe_apply_range(start, stop, kind, geo, kd, f0, q, c, s, valid, resid, neg, b, out,
                      tkind, eps, tau):
    per_channel = s.shape[1] == 1
    t1 = np.empty(_BLOCK)
    t2 = np.empty(_BLOCK)
    par = np.empty(_BLOCK)
    fit = np.empty(_BLOCK)
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        m = hi - lo
        _terms(kind, lo, hi, geo, q, t1, t2)
        dif = geo[0, lo:hi]
        for ch in range(3):
            cc, vv, rr, oo = c[ch, lo:hi], valid[ch, lo:hi], resid[ch, lo:hi], out[ch, lo:hi]
            ss = s[ch, 0:1] if per_channel else s[ch, lo:hi]
            _lobe_rho(dif, t1, t2, kd[ch], f0[ch], m, par)
            _scale(par, ss, per_channel, m)  # s rho_edit; u = resid + s rho_edit
            if tkind == ADDITIVE:
                # resid holds c where unmeasured, so the common case need not read c at all
                _finish(rr if (b == 0.0 and not neg) else cc, rr, vv, par[:m], par[:m], neg, b,
                        oo)
            else:
                for i in range(m):
                    fit[i] = cc[i] - rr[i]
                _finish_t(tkind, cc, fit[:m], par[:m], vv, ss, per_channel, eps[ch], tau, b, oo)


@njit(cache=True, nogil=True, error_model="numpy")
def _lobe_removed_range(start, stop, kind, geo, kd, f0, q, c, s, valid, resid, neg, W,
                        tkind, eps, tau):
    per_channel = s.shape[1] == 1
    t1 = np.empty(_BLOCK)
    t2 = np.empty(_BLOCK)
    par = np.empty(_BLOCK)
    fit = np.empty(_BLOCK)
    tot = 0.0
    for lo in range(start, stop, _BLOCK):
        hi = min(stop, lo + _BLOCK)
        m = hi - lo
        _terms(kind, lo, hi, geo, q, t1, t2)
        dif = geo[0, lo:hi]
        for ch in range(3):
            cc, vv, rr = c[ch, lo:hi], valid[ch, lo:hi], resid[ch, lo:hi]
            ss = s[ch, 0:1] if per_channel else s[ch, lo:hi]
            _lobe_rho(dif, t1, t2, kd[ch], f0[ch], m, par)
            _scale(par, ss, per_channel, m)
            if tkind == ADDITIVE:
                tot += _removed(cc, rr, vv, par[:m], ss, per_channel, neg, W[lo:hi])
            else:
                for i in range(m):
                    fit[i] = cc[i] - rr[i]
                tot += _lost_t(tkind, cc, fit[:m], par[:m], vv, ss, per_channel, eps[ch], tau,
                               W[lo:hi])
    return tot


@njit(cache=True, parallel=True, error_model="numpy")
def _lobe_apply_par(kind, geo, kd, f0, q, c, s, valid, resid, neg, b, out, tkind, eps, tau):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    for j in prange(chunks):
        _lobe_apply_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), kind, geo, kd, f0, q, c, s,
                          valid, resid, neg, b, out, tkind, eps, tau)


@njit(cache=True, parallel=True, error_model="numpy")
def _lobe_removed_par(kind, geo, kd, f0, q, c, s, valid, resid, neg, W, tkind, eps, tau):
    n = c.shape[1]
    chunks = (n + _CHUNK - 1) // _CHUNK
    part = np.zeros(chunks)
    for j in prange(chunks):
        part[j] = _lobe_removed_range(j * _CHUNK, min(n, (j + 1) * _CHUNK), kind, geo, kd, f0,
                                      q, c, s, valid, resid, neg, W, tkind, eps, tau)
    return part.sum()


# -- per-sample geometry (numba) -----------------------------------------------------------------
#
# The rows are what the numpy formulas of the models compute at each direction pair (local frame
# of models.base.local_frame: h = (wi + wo) / |wi + wo|, cos_d = wi . h, above = cos_i > 0 and
# cos_o > 0), in one pass with the same operations in the same order (the GGX and ABC rows equal
# those of numpy bit for bit; Ashikhmin-Shirley's pow and log may differ from numpy's in the last
# bit); non-finite values become 0 as the kernels expect, except where a row says otherwise.

_DBL_MAX = np.finfo(np.float64).max
_NO_EPS = np.zeros(3)


@njit(cache=True, nogil=True, error_model="numpy")
def _frame(wi, wo, i):
    ci, co = wi[i, 2], wo[i, 2]
    hx, hy, hz = wi[i, 0] + wo[i, 0], wi[i, 1] + wo[i, 1], wi[i, 2] + wo[i, 2]
    n = math.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / n, hy / n, hz / n
    cd = wi[i, 0] * hx + wi[i, 1] * hy + wi[i, 2] * hz
    return ci, co, hx, hy, hz, cd, ci > 0.0 and co > 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def _clip01(x):
    """np.clip(x, 0, 1): NaN stays NaN."""
    if x < 0.0:
        return 0.0
    if x > 1.0:
        return 1.0
    return x


@njit(cache=True, nogil=True, error_model="numpy")
def _finite(x):
    """np.nan_to_num(x, nan=0, posinf=0) (neginf: the most negative double)."""
    if x != x or x == math.inf:
        return 0.0
    if x == -math.inf:
        return -_DBL_MAX
    return x


@njit(cache=True, nogil=True, error_model="numpy")
def _schlick(cd):
    m = _clip01(1.0 - cd)
    m2 = m * m
    return m2 * m2 * m


@njit(cache=True, nogil=True, error_model="numpy")
def _ggx_rows(wi, wo, geo):
    for i in range(wi.shape[0]):
        ci, co, hx, hy, hz, cd, above = _frame(wi, wo, i)
        geo[0, i] = _INV_PI if above else 0.0
        geo[1, i] = _finite(hx**2 + hy**2)
        geo[2, i] = _finite(hz**2)
        geo[3, i] = _finite(_clip01(ci))
        geo[4, i] = _finite(_clip01(co))
        geo[5, i] = _finite(_schlick(cd))
        geo[6, i] = 1.0 if above else 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def _abc_rows(wi, wo, geo):
    for i in range(wi.shape[0]):
        ci, co, _, _, hz, cd, above = _frame(wi, wo, i)
        ch = _clip01(hz)
        t = 2.0 * ch * _minimum(ci, co) / cd
        g = _minimum(1.0, t)
        gfac = g * _INV_PI / (ci * co)
        geo[0, i] = _INV_PI if above else 0.0
        geo[1, i] = _finite(1.0 - ch)
        geo[2, i] = _finite(gfac) if above else 0.0
        geo[3, i] = _finite(_clip01(cd))


@njit(cache=True, nogil=True, error_model="numpy")
def _minimum(a, b):
    """np.minimum: NaN propagates."""
    if a != a or b != b:
        return a + b
    return a if a < b else b


@njit(cache=True, nogil=True, error_model="numpy")
def _as_rows(wi, wo, norm, geo):
    for i in range(wi.shape[0]):
        ci0, co0, _, _, hz, cd, above = _frame(wi, wo, i)
        ci, co = _clip01(ci0), _clip01(co0)
        k1 = norm * (1.0 - (1.0 - 0.5 * ci) ** 5.0) * (1.0 - (1.0 - 0.5 * co) ** 5.0)
        geo[0, i] = k1 if above and k1 == k1 else 0.0  # ci, co in [0, 1]: k1 is finite
        # ln cos_h in [-inf, 0]; the most negative double where it is -inf or undefined or the
        # sample is below the horizon: exp(n x) is then 0 for every exponent n >= 1
        ln = math.log(_clip01(hz))
        geo[1, i] = ln if above and ln > -math.inf else -_DBL_MAX
        inv = 1.0 / (cd * max(ci0, co0))
        geo[2, i] = inv if above and abs(inv) < math.inf else 0.0
        geo[3, i] = _schlick(1.0 if cd != cd else cd) if above else 0.0


def _pairs(wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (np.ascontiguousarray(wi, np.float64).reshape(-1, 3),
            np.ascontiguousarray(wo, np.float64).reshape(-1, 3))


def ggx_geometry(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """(7, N) rows of the GGX kernels: 1/pi or 0, sin^2 h, cos^2 h, cos_i, cos_o (clipped to
    [0, 1]), Schlick weight, above the horizon (1 or 0)."""
    wi, wo = _pairs(wi, wo)
    geo = np.empty((7, wi.shape[0]))
    _ggx_rows(wi, wo, geo)
    return geo


def abc_geometry(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """(4, N) rows of the ABC kernels: 1/pi, 1 - cos_h, G / (pi cos_i cos_o) and wi.h, with the
    factors 0 below the horizon (G = min(1, 2 cos_h min(cos_i, cos_o) / cos_d))."""
    wi, wo = _pairs(wi, wo)
    geo = np.empty((4, wi.shape[0]))
    _abc_rows(wi, wo, geo)
    return geo


def as_geometry(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """(4, N) rows of the Ashikhmin-Shirley kernels: K1, ln cos_h, 1 / (cos_d max(cos_i, cos_o))
    and the Schlick weight, all 0 (ln: the most negative double) below the horizon."""
    from ..models.ashikhmin_shirley import DIFFUSE_NORM

    wi, wo = _pairs(wi, wo)
    geo = np.empty((4, wi.shape[0]))
    _as_rows(wi, wo, DIFFUSE_NORM, geo)
    return geo


_GEOMETRY_BUILDERS = {}  # kind -> builder, filled below
_GEOMETRY: dict = {}  # (kind, id(wi), id(wo)) -> (wi, wo, rows): a small cache
_GEOMETRY_SIZE = 4


def shared_geometry(kind: int, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """The kernels' per-sample rows for a sampling, cached by the direction arrays' identity.

    Every MERL table shares one set of bin-centre directions, so the geometry is computed once
    per process and model kind, not once per table: publishing ten tables pays for it once.
    """
    key = (kind, id(wi), id(wo))
    hit = _GEOMETRY.get(key)
    if hit is not None and hit[0] is wi and hit[1] is wo:
        return hit[2]
    rows = _GEOMETRY_BUILDERS[kind](wi, wo)
    rows.flags.writeable = False
    while len(_GEOMETRY) >= _GEOMETRY_SIZE:
        _GEOMETRY.pop(next(iter(_GEOMETRY)), None)
    _GEOMETRY[key] = (wi, wo, rows)
    return rows


def lobe_params(kind: int, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kd, f0, q) of the lobe kernels for checked parameters ``p`` of a model ``kind``."""
    kd = np.asarray(p["diffuse"], np.float64)
    if kind == GGX:
        return kd, np.asarray(p["specular"], np.float64), np.array([p["roughness"] ** 4])
    if kind == ASHIKHMIN_SHIRLEY:
        f0 = np.asarray(p["specular"], np.float64)
        return kd * (1.0 - f0), f0, np.array([p["exponent"]], np.float64)
    q = np.array([p["B"], p["C"], p["ior"]], np.float64)
    return kd, np.asarray(p["A"], np.float64), q


def lobe_rho(kind: int, geo: np.ndarray, p, s: np.ndarray, valid: np.ndarray,
             parallel: bool) -> np.ndarray:
    """s rho(p) (3, N) where ``valid`` (3, N), 0 elsewhere (and below the horizon).

    The full-edit kernel with c = resid = 0 and no blend computes exactly max(0, s rho(p)).
    """
    zeros = np.zeros(valid.shape)  # calloc: costs nothing until read
    out = np.empty(valid.shape)
    kd, f0, q = lobe_params(kind, p)
    if parallel:
        with _PAR_LOCK:
            _lobe_apply_par(kind, geo, kd, f0, q, zeros, s, valid, zeros, False, 0.0, out,
                            ADDITIVE, _NO_EPS, 0.0)
    else:
        _lobe_apply_range(0, zeros.shape[1], kind, geo, kd, f0, q, zeros, s, valid, zeros,
                          False, 0.0, out, ADDITIVE, _NO_EPS, 0.0)
    return out


def model_rho(model, params, wi: np.ndarray, wo: np.ndarray) -> np.ndarray | None:
    """rho(params) (3, N) of a lobe model at (N, 3) directions from its kernel; None for a
    model without one.

    The per-sample geometry is cached by the direction arrays' identity
    (:func:`shared_geometry`): evaluating many parameters at the same arrays (the albedo
    quadrature of :mod:`brdf_usd.physics`) costs one pass each.
    """
    kind = _kind(model)
    if kind is None:
        return None
    n = wi.shape[0]
    return lobe_rho(kind, shared_geometry(kind, wi, wo), model.check(params),
                    np.ones((3, 1)), np.ones((3, n), bool), n >= _PAR_MIN)


# -- the editor's fast path -------------------------------------------------------------------


#: The lobe kernel of each model spec's ``kernel`` name (:class:`~brdf_usd.models.base.Model`).
_KINDS = {"ggx": GGX, "ashikhmin_shirley": ASHIKHMIN_SHIRLEY, "abc": ABC}


def _kind(model) -> int | None:
    return _KINDS.get(model.kernel)


class FastPath:
    """Kernels bound to one model at its sample directions; the passes read an
    :class:`~brdf_usd.edit.arrays.EditArrays` and return None where no kernel applies.

    ``parallel``: run on all cores where the table is large enough (else one).
    """

    def __init__(self, model, wi, wo, parallel: bool = True):
        self.kind = _kind(model)
        self.parallel = bool(parallel)
        self._wi, self._wo = wi, wo

    def prepare(self) -> None:
        _ = self.geometry

    @cached_property
    def geometry(self) -> np.ndarray | None:
        """The full-edit kernels' per-sample rows (computed on first use); None without one."""
        if self.kind is None:
            return None
        return shared_geometry(self.kind, self._wi, self._wo)

    def _par(self, a) -> bool:
        return self.parallel and a.size >= _PAR_MIN

    def scaled_rho(self, a, p) -> np.ndarray | None:
        """s rho(p) (3, N) on measured coefficients, 0 on unmeasured ones; None without a kernel."""
        geo = self.geometry
        if geo is None:
            return None
        return lobe_rho(self.kind, geo, p, a.s_compact, a.valid, self._par(a))

    def stream_plan(self, a) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """(runs, groups, packed basis (K, M), packed offset (M,) or None) of the maskless
        colour pass (see :func:`measured_runs`); None where it does not apply (validity
        differing across channels, per-sample factors)."""
        if "_stream" not in self.__dict__:
            v = a.valid
            ok = a.s_compact.shape[1] == 1 and bool(np.array_equal(v[0], v[1])
                                                    and np.array_equal(v[0], v[2]))
            if ok:
                runs = measured_runs(v[0])
                basis, offset = a.basis_offset
                packed = np.ascontiguousarray(basis[:, v[0]])
                off = None if offset is None else np.ascontiguousarray(offset[v[0]])
                self._stream = (runs, run_groups(runs), packed, off)
            else:
                self._stream = None
        return self._stream

    def removed(self, a, p, dx, tk: int, tau: float) -> float | None:
        """sum_k W_k |T_k - u_k| / s_k of an edit (see ``EditSession.clamped_fraction``)."""
        c, s, valid, neg, eps = a.c, a.s_compact, a.valid, a.has_negative, a.eps_rho
        if dx is not None:
            resid = c if tk == ADDITIVE else a.residual
            if self._par(a):
                with _PAR_LOCK:
                    return float(_lin_removed_par(c, s, valid, a.basis, dx, neg, a.weights,
                                                  resid, tk, eps, tau))
            return float(_lin_removed_range(0, a.size, c, s, valid, a.basis, dx, neg,
                                            a.weights, resid, tk, eps, tau))
        geo = self.geometry
        if geo is None:
            return None
        kd, f0, q = lobe_params(self.kind, p)
        if self._par(a):
            with _PAR_LOCK:
                return float(_lobe_removed_par(self.kind, geo, kd, f0, q, c, s, valid,
                                               a.residual, neg, a.weights, tk, eps, tau))
        return float(_lobe_removed_range(0, a.size, self.kind, geo, kd, f0, q, c, s, valid,
                                         a.residual, neg, a.weights, tk, eps, tau))

    def apply(self, a, p, dx, b: float, tk: int, tau: float, out: np.ndarray | None = None,
              primed: bool = False) -> np.ndarray | None:
        """The edited (3, N) coefficients, written into ``out`` when given; ``primed``: ``out``
        already holds c on every unmeasured coefficient (an earlier result)."""
        c, s, valid, neg, eps = a.c, a.s_compact, a.valid, a.has_negative, a.eps_rho
        if dx is None and self.geometry is None:
            return None
        if out is None:
            out, primed = np.empty_like(c), False
        par = self._par(a)
        if dx is not None and b == 0.0:
            plan = self.stream_plan(a)
            if plan is not None and (tk == ADDITIVE or plan[3] is not None):
                runs, groups, packed, off = plan
                fill = not primed  # a new buffer: unmeasured coefficients are copied from c
                with _PAR_LOCK:
                    if tk == ADDITIVE and par:
                        _lin_runs_par(groups, runs, c, s, packed, dx, fill, out)
                    elif tk == ADDITIVE:
                        _lin_runs_range(0, len(runs), runs, c, s, packed, dx, fill, out)
                    elif par:
                        _lin_runs_t_par(groups, runs, c, s, packed, off, a.x_fit, dx, fill,
                                        out, tk, eps, tau)
                    else:
                        _lin_runs_t_range(0, len(runs), runs, c, s, packed, off, a.x_fit, dx,
                                          fill, out, tk, eps, tau)
                return out
        if dx is not None:
            # the residual (the fitted table) enters the blend and the ratio and auto transfers
            resid = a.residual if (b > 0.0 or tk != ADDITIVE) else c
            if par:
                with _PAR_LOCK:
                    _lin_apply_par(c, s, valid, a.basis, dx, resid, neg, b, out, tk, eps, tau)
            else:
                _lin_apply_range(0, a.size, c, s, valid, a.basis, dx, resid, neg, b, out,
                                 tk, eps, tau)
            return out
        kd, f0, q = lobe_params(self.kind, p)
        if par:
            with _PAR_LOCK:
                _lobe_apply_par(self.kind, self.geometry, kd, f0, q, c, s, valid, a.residual,
                                neg, b, out, tk, eps, tau)
        else:
            _lobe_apply_range(0, a.size, self.kind, self.geometry, kd, f0, q, c, s, valid,
                              a.residual, neg, b, out, tk, eps, tau)
        return out


_GEOMETRY_BUILDERS.update({GGX: ggx_geometry, ASHIKHMIN_SHIRLEY: as_geometry, ABC: abc_geometry})


def fast_model(model, wi, wo, parallel: bool = True) -> FastPath:
    """The kernels for one model at the given sample directions."""
    return FastPath(model, wi, wo, parallel)
