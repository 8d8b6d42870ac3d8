"""numba kernels of colour-only edits: ``u = c + s sum_k basis_k dx_k``, for every model.

Each kernel fuses one edit into a single pass over the channel-major (3, N) arrays of an
:class:`~brdf_usd.edit.arrays.EditArrays`, with the formulas of the numpy path of
:class:`~brdf_usd.edit.EditSession` (which the tests compare them against). Every kernel is a
serial ``*_range`` function over samples ``[start, stop)`` (cached on disk); the parallel drivers
run chunks of samples on a thread pool (:func:`brdf_usd._parallel.chunked`; the kernels release
the GIL). The passes are memory-bound (a colour
edit into a reused buffer moves less memory than one copy of the table, as it touches measured
samples only); the numpy error model is what lets LLVM vectorise the loops.
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np
from numba import njit

from .._parallel import chunked, over
from ..models._numba import BLOCK, CHUNK, FAST, STEP
from ._transfer_codes import ADDITIVE, AUTO, RATIO
from ._transfer_kernels import auto_one, ratio_one, transfer_one

# -- linear (colour-only) edits ---------------------------------------------------------------
#
# Layout: c, valid, resid, out are (3, N) C-contiguous; s is (3, M) with M = 1 (factors per
# channel, as MERL) or M = N. Loops run channel by channel inside chunks of samples, branch-free
# in the inner loop, so LLVM vectorises them.


@njit(cache=True, nogil=True, error_model="numpy", **STEP)
def _scale(d, ss, per_channel, m):
    """d[:m] *= s (one factor per channel, or one per sample)."""
    if per_channel:
        s0 = ss[0]
        for i in range(m):
            d[i] *= s0
    else:
        for i in range(m):
            d[i] *= ss[i]


@njit(cache=True, nogil=True, error_model="numpy", **STEP)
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


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST, **STEP)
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


def _finish_t_for(kind):
    @njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST, **STEP)
    def _finish_t(cc, ff, ee, gg, vv, ss, per_channel, eps, tau, b, oo):
        """One channel of one block under the ratio or auto transfer ``kind``
        (:mod:`brdf_usd.edit.transfer`): out = valid ? (1 - b) T(c, f, e) + b e : c, with
        f = s rho_fit, e = s rho_edit, g = s rho at the edited lobe with the fit's colours (f
        itself for a colour-only edit). One loop per factor layout, so that LLVM vectorises
        each."""
        m = cc.shape[0]
        tau2 = tau * tau
        if per_channel:
            se = ss[0] * eps
            if kind == RATIO:
                for i in range(m):
                    oo[i] = ratio_one(cc[i], ff[i], ee[i], se) if vv[i] else cc[i]
            else:
                for i in range(m):
                    oo[i] = auto_one(cc[i], ff[i], ee[i], gg[i], se, tau2) if vv[i] else cc[i]
        else:
            for i in range(m):
                r = transfer_one(kind, cc[i], ff[i], ee[i], gg[i], ss[i] * eps, tau)
                oo[i] = r if vv[i] else cc[i]
        if b > 0.0:
            for i in range(m):
                if vv[i]:
                    oo[i] = (1.0 - b) * oo[i] + b * ee[i]

    return _finish_t


@njit(cache=True, nogil=True, error_model="numpy", **STEP)
def _departure(cc, ff, ee, tt, vv, ss, per_channel, ww):
    """One channel of one block: sum of W |T - (c + e - f)| / s over measured samples, what the
    ratio or auto transfer changes of the residual, with ``tt`` the transferred coefficients
    (:func:`_finish_t` without blend)."""
    acc = 0.0
    for i in range(cc.shape[0]):
        if vv[i]:
            si = ss[0] if per_channel else ss[i]
            acc += ww[i] * abs(tt[i] - (cc[i] + (ee[i] - ff[i]))) / si
    return acc


# Each transfer's steps are compiled apart (the transfer a constant of the closure), and the
# selectors below are inlined into their callers: a kernel built for one transfer (the lobe
# kernels, :mod:`._lobe_kernels`) compiles that transfer's steps alone.
_finish_ratio, _finish_auto = _finish_t_for(RATIO), _finish_t_for(AUTO)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _finish_t(kind, cc, ff, ee, gg, vv, ss, per_channel, eps, tau, b, oo):
    """:func:`_finish_t_for`'s step of transfer ``kind`` (ratio or auto)."""
    if kind == RATIO:
        _finish_ratio(cc, ff, ee, gg, vv, ss, per_channel, eps, tau, b, oo)
    else:
        _finish_auto(cc, ff, ee, gg, vv, ss, per_channel, eps, tau, b, oo)


@njit(cache=True, nogil=True, error_model="numpy", **STEP)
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
    sd = np.empty(BLOCK)
    par = np.empty(BLOCK)
    fit = np.empty(BLOCK)
    for lo in range(start, stop, BLOCK):
        hi = min(stop, lo + BLOCK)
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
                _finish_t(kind, cc, fit[:m], par[:m], fit[:m], vv, ss, per_channel, eps[ch], tau, b,
                          oo)


@njit(cache=True, nogil=True, error_model="numpy")
def _lin_removed_range(start, stop, c, s, valid, basis, dx, neg, W, resid, kind, eps, tau):
    per_channel = s.shape[1] == 1
    sd = np.empty(BLOCK)
    par = np.empty(BLOCK)
    fit = np.empty(BLOCK)
    tt = np.empty(BLOCK)
    tot = 0.0
    for lo in range(start, stop, BLOCK):
        hi = min(stop, lo + BLOCK)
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
                _finish_t(kind, cc, fit[:m], par[:m], fit[:m], vv, ss, per_channel, eps[ch], tau,
                          0.0, tt[:m])
                tot += _departure(cc, fit[:m], par[:m], tt[:m], vv, ss, per_channel, W[lo:hi])
    return tot


def _lin_apply_par(c, s, valid, basis, dx, resid, neg, b, out, kind, eps, tau):
    """:func:`_lin_apply_range` over every sample, in chunks on the thread pool."""
    chunked(_lin_apply_range, c.shape[1], c, s, valid, basis, dx, resid, neg, b, out, kind,
            eps, tau)


def _lin_removed_par(c, s, valid, basis, dx, neg, W, resid, kind, eps, tau):
    """:func:`_lin_removed_range` over every sample, in chunks on the thread pool."""
    return sum(chunked(_lin_removed_range, c.shape[1], c, s, valid, basis, dx, neg, W, resid,
                       kind, eps, tau))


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


def run_groups(runs: np.ndarray, size: int = CHUNK) -> np.ndarray:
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


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST)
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
                        oo[i] = auto_one(cc[i], f, f + b0[i] * d0 + b1[i] * d1, f, ec, tau2)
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
                    out[ch, i] = auto_one(c[ch, i], f, f + d, f, se[ch], tau2)


def _lin_runs_t_par(groups, runs, c, s, basis, offset, xf, dx, fill, out, kind, eps, tau):
    """:func:`_lin_runs_t_range` over the run groups, on the thread pool."""
    over(_lin_runs_t_range, pairwise(groups), runs, c, s, basis, offset, xf, dx,
         fill, out, kind, eps, tau)


def _lin_runs_par(groups, runs, c, s, basis, dx, fill, out):
    """:func:`_lin_runs_range` over the run groups, on the thread pool."""
    over(_lin_runs_range, pairwise(groups), runs, c, s, basis, dx, fill, out)
