"""numba kernels of full edits of the lobe models (GGX, Ashikhmin-Shirley, ABC).

They evaluate the model at the edited parameters from cached per-sample geometry (the models'
kernels, :mod:`brdf_usd.models._kernels`) and apply ``u = (c - s rho_fit) + s rho_edit`` in one
pass, with the formulas of the numpy path (the tests check every registered model's kernels
against ``Model.evaluate``). A model names its kernel in its spec (``Model.kernel``); any other
model uses the numpy path for edits of its nonlinear parameters. A GGX edit costs about three
copies of the table.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._parallel import chunked
from ..models._kernels import _lobe_rho, _terms, per_kind
from ..models._numba import BLOCK
from ._linear_kernels import _finish, _finish_t, _lost_t, _removed, _scale  # per-channel steps
from ._transfer_codes import ADDITIVE


def _lobe_apply_for(kind):
    @njit(cache=True, nogil=True, error_model="numpy")
    def _lobe_apply_range(start, stop, geo, kd, f0, q, c, s, valid, resid, neg, b, out,
                          tkind, eps, tau, kd_fit, f0_fit):
        per_channel = s.shape[1] == 1
        t1 = np.empty(BLOCK)
        t2 = np.empty(BLOCK)
        par = np.empty(BLOCK)
        fit = np.empty(BLOCK)
        shp = np.empty(BLOCK)
        for lo in range(start, stop, BLOCK):
            hi = min(stop, lo + BLOCK)
            m = hi - lo
            _terms(kind, lo, hi, geo, q, t1, t2)
            dif = geo[0, lo:hi]
            for ch in range(3):
                cc, vv, oo = c[ch, lo:hi], valid[ch, lo:hi], out[ch, lo:hi]
                rr = resid[ch, lo:hi]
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
                    _lobe_rho(dif, t1, t2, kd_fit[ch], f0_fit[ch], m, shp)  # the edited lobe
                    _scale(shp, ss, per_channel, m)
                    _finish_t(tkind, cc, fit[:m], par[:m], shp[:m], vv, ss, per_channel, eps[ch],
                              tau, b, oo)

    return _lobe_apply_range


def _lobe_removed_for(kind):
    @njit(cache=True, nogil=True, error_model="numpy")
    def _lobe_removed_range(start, stop, geo, kd, f0, q, c, s, valid, resid, neg, W,
                            tkind, eps, tau, kd_fit, f0_fit):
        per_channel = s.shape[1] == 1
        t1 = np.empty(BLOCK)
        t2 = np.empty(BLOCK)
        par = np.empty(BLOCK)
        fit = np.empty(BLOCK)
        shp = np.empty(BLOCK)
        tot = 0.0
        for lo in range(start, stop, BLOCK):
            hi = min(stop, lo + BLOCK)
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
                    _lobe_rho(dif, t1, t2, kd_fit[ch], f0_fit[ch], m, shp)
                    _scale(shp, ss, per_channel, m)
                    tot += _lost_t(tkind, cc, fit[:m], par[:m], shp[:m], vv, ss, per_channel,
                                   eps[ch], tau, W[lo:hi])
        return tot

    return _lobe_removed_range


LOBE_APPLY = per_kind(_lobe_apply_for)  # kind -> kernel over samples [start, stop)
LOBE_REMOVED = per_kind(_lobe_removed_for)


def _lobe_apply_par(kind, geo, kd, f0, q, c, s, valid, resid, neg, b, out, tkind, eps, tau,
                    kd_fit, f0_fit):
    """The kernel of ``kind`` (:data:`LOBE_APPLY`) over every sample, in chunks on the thread
    pool."""
    chunked(LOBE_APPLY[kind], c.shape[1], geo, kd, f0, q, c, s, valid, resid, neg, b, out,
            tkind, eps, tau, kd_fit, f0_fit)


def _lobe_removed_par(kind, geo, kd, f0, q, c, s, valid, resid, neg, W, tkind, eps, tau,
                      kd_fit, f0_fit):
    """The kernel of ``kind`` (:data:`LOBE_REMOVED`) over every sample, in chunks on the thread
    pool."""
    return sum(chunked(LOBE_REMOVED[kind], c.shape[1], geo, kd, f0, q, c, s, valid, resid, neg,
                       W, tkind, eps, tau, kd_fit, f0_fit))
