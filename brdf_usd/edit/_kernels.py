"""The edit's fast path: numba kernels bound to one model, over an :class:`EditArrays`.

:class:`FastPath` chooses the pass of an edit: the colour-only kernels of
:mod:`._linear_kernels` (the maskless streaming pass where every channel shares its validity and
the factors are per channel, as in MERL), or the full-edit kernels of :mod:`._lobe_kernels` for
the models that name one (``Model.kernel``); None where no kernel applies, and the numpy path of
:class:`~brdf_usd.edit.EditSession` runs instead.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ..models._kernels import _kind, lobe_params, shared_geometry
from ..models._numba import PAR_MIN
from ._linear_kernels import (
    _lin_apply_par,
    _lin_apply_range,
    _lin_removed_par,
    _lin_removed_range,
    _lin_runs_par,
    _lin_runs_range,
    _lin_runs_t_par,
    _lin_runs_t_range,
    measured_runs,
    run_groups,
)
from ._lobe_kernels import lobe_apply, lobe_removed, lobe_rho
from ._transfer_codes import ADDITIVE, AUTO


class FastPath:
    """Kernels bound to one model at its sample directions; the passes read an
    :class:`~brdf_usd.edit.arrays.EditArrays` and return None where no kernel applies.

    ``parallel``: run on all cores where the table is large enough (else one).
    """

    def __init__(self, model, wi, wo, parallel: bool = True, transfer: int = AUTO):
        self.model = model
        self.kind = _kind(model)
        self.parallel = bool(parallel)
        #: the edits' transfer: its lobe kernel also evaluates the model (:meth:`scaled_rho`,
        #: :meth:`rho_at`), so that an edit compiles one lobe kernel
        self.tkind = int(transfer)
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
        return self.parallel and a.size >= PAR_MIN

    def scaled_rho(self, a, p) -> np.ndarray | None:
        """s rho(p) (3, N) on measured coefficients, 0 on unmeasured ones; None without a kernel."""
        geo = self.geometry
        if geo is None:
            return None
        kd, f0, q = lobe_params(self.kind, p)
        return lobe_rho(self.kind, self.tkind, self._par(a), geo, kd, f0, q, a.s_compact,
                        a.valid)

    def rho_at(self, p, wi, wo) -> np.ndarray | None:
        """rho(p) (3, n) at (n, 3) directions, as :func:`brdf_usd.models._kernels.model_rho`
        (floored at 0; the geometry cached by the arrays' identity) but by this edit's lobe
        kernel; None without a kernel."""
        if self.kind is None:
            return None
        n = wi.shape[0]
        kd, f0, q = lobe_params(self.kind, self.model.check(p))
        return lobe_rho(self.kind, self.tkind, self.parallel and n >= PAR_MIN,
                        shared_geometry(self.kind, wi, wo), kd, f0, q, np.ones((3, 1)),
                        np.ones((3, n), bool))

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
                return float(_lin_removed_par(c, s, valid, a.basis, dx, neg, a.weights,
                                              resid, tk, eps, tau))
            return float(_lin_removed_range(0, a.size, c, s, valid, a.basis, dx, neg,
                                            a.weights, resid, tk, eps, tau))
        geo = self.geometry
        if geo is None:
            return None
        kd, f0, q = lobe_params(self.kind, p)
        kf, ff, _ = lobe_params(self.kind, a.fit_params)
        return lobe_removed(self.kind, tk, self._par(a), geo, kd, f0, q, c, s, valid, a.residual,
                            neg, a.weights, eps, tau, kf, ff)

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
                _lin_apply_par(c, s, valid, a.basis, dx, resid, neg, b, out, tk, eps, tau)
            else:
                _lin_apply_range(0, a.size, c, s, valid, a.basis, dx, resid, neg, b, out,
                                 tk, eps, tau)
            return out
        kd, f0, q = lobe_params(self.kind, p)
        kf, ff, _ = lobe_params(self.kind, a.fit_params)  # the edited lobe with the fit's colours
        lobe_apply(self.kind, tk, par, self.geometry, kd, f0, q, c, s, valid, a.residual, neg, b,
                   out, eps, tau, kf, ff)
        return out


def fast_model(model, wi, wo, parallel: bool = True, transfer: int = AUTO) -> FastPath:
    """The kernels for one model at the given sample directions, for edits under ``transfer``
    (a code of :mod:`._transfer_codes`; another transfer works too, at the cost of a second
    lobe kernel)."""
    return FastPath(model, wi, wo, parallel, transfer)
