"""numba kernels of full edits of the lobe models (GGX, Ashikhmin-Shirley, ABC).

They evaluate the model at the edited parameters from cached per-sample geometry (the models'
kernels, :mod:`brdf_usd.models._kernels`) and apply ``u = (c - s rho_fit) + s rho_edit`` in one
pass, with the formulas of the numpy path (the tests check every registered model's kernels
against ``Model.evaluate``). A model names its kernel in its spec (``Model.kernel``); any other
model uses the numpy path for edits of its nonlinear parameters. A GGX edit costs about three
copies of the table.

Each kernel is built for one model kind, transfer and factor layout (:data:`LOBE_PASS`, keyed
``(kind, transfer, per_channel)``: a :class:`~brdf_usd.models._numba.Specialised` table), so
an edit compiles the one model's terms and the one transfer's steps it runs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._parallel import chunked
from ..models._kernels import _lobe_rho, _terms
from ..models._numba import BLOCK, Specialised, frozen
from ._linear_kernels import _departure, _finish, _finish_t, _removed, _scale  # per-channel steps
from ._transfer_codes import ADDITIVE


def _lobe_pass_for(kind, tkind, per_channel):
    @njit(cache=True, nogil=True, error_model="numpy")
    def _lobe_pass(start, stop, mode, geo, kd, f0, q, c, s, valid, resid, neg, b, W, out, eps,
                   tau, kd_fit, f0_fit):
        """Over samples [start, stop), by ``mode``: the edited coefficients into ``out``
        (:data:`APPLY`); the sum of W |T - u| / s (:data:`LOST`; ``out`` untouched, ``b``
        unused); max(0, s rho(kd, f0, q)) where ``valid``, 0 elsewhere, into ``out`` (:data:`RHO`;
        only ``geo``, ``kd``, ``f0``, ``q``, ``s`` and ``valid`` read)."""
        pc = bool(per_channel)  # a plain value for the steps
        t1 = np.empty(BLOCK)
        t2 = np.empty(BLOCK)
        par = np.empty(BLOCK)
        fit = np.empty(BLOCK)
        shp = np.empty(BLOCK)
        tt = np.empty(BLOCK)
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
                _scale(par, ss, pc, m)  # s rho_edit; u = resid + s rho_edit
                if mode == RHO:
                    oo = out[ch, lo:hi]
                    for i in range(m):
                        oo[i] = max(par[i], 0.0) if vv[i] else 0.0
                elif tkind == ADDITIVE:
                    if mode == LOST:
                        tot += _removed(cc, rr, vv, par[:m], ss, pc, neg, W[lo:hi])
                    else:
                        # resid holds c where unmeasured, so the common case need not read c
                        _finish(rr if (b == 0.0 and not neg) else cc, rr, vv, par[:m], par[:m],
                                neg, b, out[ch, lo:hi])
                else:
                    for i in range(m):
                        fit[i] = cc[i] - rr[i]
                    _lobe_rho(dif, t1, t2, kd_fit[ch], f0_fit[ch], m, shp)  # the edited lobe
                    _scale(shp, ss, pc, m)
                    if mode == LOST:
                        _finish_t(tkind, cc, fit[:m], par[:m], shp[:m], vv, ss, pc, eps[ch],
                                  tau, 0.0, tt[:m])
                        tot += _departure(cc, fit[:m], par[:m], tt[:m], vv, ss, pc, W[lo:hi])
                    else:
                        _finish_t(tkind, cc, fit[:m], par[:m], shp[:m], vv, ss, pc, eps[ch],
                                  tau, b, out[ch, lo:hi])
        return tot

    return _lobe_pass


#: The passes of one kernel: the edit, its clamped fraction, the model alone.
APPLY, LOST, RHO = 0, 1, 2
#: (kind, transfer, per_channel) -> kernel over samples [start, stop); ``per_channel``: factors
#: one per channel (s (3, 1)) rather than one per sample (s (3, N)). One kernel serves the
#: edit, its clamped fraction and the model's values that the edit needs (its residual, its
#: energy samples), which share all but their last step: an edit compiles their common part
#: once. (:func:`brdf_usd.models._kernels.lobe_rho` is the model's pass outside an edit.)
LOBE_PASS = Specialised(_lobe_pass_for)
_NO_WEIGHTS = frozen(np.empty(0))
_NO_TABLE = frozen(np.empty((3, 0)))
_NO_EPS = np.zeros(3)  # of eps_rho's type (writeable): one specialisation


def lobe_apply(kind, tkind, parallel, geo, kd, f0, q, c, s, valid, resid, neg, b, out, eps,
               tau, kd_fit, f0_fit) -> None:
    """The edited coefficients into ``out``: the kernel of (``kind``, ``tkind``, the layout of
    ``s``) over every sample, in chunks on the thread pool where ``parallel``."""
    kernel = LOBE_PASS[int(kind), int(tkind), s.shape[1] == 1]
    args = (APPLY, geo, kd, f0, q, c, s, valid, resid, neg, b, _NO_WEIGHTS, out, eps, tau,
            kd_fit, f0_fit)
    if parallel:
        chunked(kernel, c.shape[1], *args)
    else:
        kernel(0, c.shape[1], *args)


def lobe_removed(kind, tkind, parallel, geo, kd, f0, q, c, s, valid, resid, neg, W, eps, tau,
                 kd_fit, f0_fit) -> float:
    """sum_k W_k |T_k - u_k| / s_k of a lobe edit (see ``EditSession.clamped_fraction``), as
    :func:`lobe_apply` runs its kernel."""
    kernel = LOBE_PASS[int(kind), int(tkind), s.shape[1] == 1]
    args = (LOST, geo, kd, f0, q, c, s, valid, resid, neg, 0.0, W, np.empty((3, 0)), eps, tau,
            kd_fit, f0_fit)
    if parallel:
        return float(sum(chunked(kernel, c.shape[1], *args)))
    return float(kernel(0, c.shape[1], *args))


def lobe_rho(kind, tkind, parallel, geo, kd, f0, q, s, valid) -> np.ndarray:
    """s rho(kd, f0, q) (3, N) where ``valid`` (3, N), 0 elsewhere, floored at 0, by the kernel
    of (``kind``, ``tkind``, the layout of ``s``) as :func:`lobe_apply` runs it."""
    s, valid = frozen(s), frozen(valid)  # read-only inputs: one specialisation of the kernel
    out = np.empty(valid.shape)
    kernel = LOBE_PASS[int(kind), int(tkind), s.shape[1] == 1]
    args = (RHO, geo, kd, f0, q, _NO_TABLE, s, valid, _NO_TABLE, False, 0.0, _NO_WEIGHTS, out,
            _NO_EPS, 0.0, kd, f0)
    if parallel:
        chunked(kernel, valid.shape[1], *args)
    else:
        kernel(0, valid.shape[1], *args)
    return out
