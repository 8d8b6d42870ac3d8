"""The numeric edit session: edits of one measured BRDF against one fit, caches kept between edits.

The formulas are those of :mod:`brdf_usd.edit` (the transfer, the blend); this module holds the
caches and the numpy reference path, and hands the fast path to :mod:`._kernels`.
"""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Mapping
from functools import cached_property

import numpy as np

from ..measured.base import MeasuredBrdf
from ..models import resolve as _model
from ..models.base import Model, Params, Value
from .deltas import _SAME_RTOL, auto_blend, check_blend
from .transfer import (
    ADDITIVE,
    AUTO,
    DEFAULT_TRANSFER,
    EPS_REL,
    LOBE_SAMPLES,
    TAU,
    check_eps,
    check_transfer,
    eps_for,
    lobe_change,
    lobe_tau,
    tau_for,
    transfer,
    transfer_code,
)


def _same(a: Value, b: Value, rtol: float = 0.0) -> bool:
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= rtol * np.abs(b)))


# -- the editor -------------------------------------------------------------------------------


class EditSession:
    """Edits of one measured BRDF against one fit, with everything that does not change cached.

    Parameters
    ----------
    measured : the measured BRDF (any format of the protocol).
    model : a model name of :data:`brdf_usd.MODELS` or a :class:`~brdf_usd.models.base.Model`.
    fit_params : the fitted parameters (missing ones take the model's defaults).
    kernels : use the numba kernels where one exists for the model (default); ``False`` forces
        the numpy formulas (the reference the kernels are tested against).
    parallel : run the numba kernels on all cores (default) or on one.
    prepare : compute every cache at construction (default, for interactive edits: the model
        is evaluated once at every sample direction, ``rho(p_fit)``, with its linear basis);
        ``False`` computes each cache on first need (one-shot edits, as :func:`edit`).

    :meth:`apply` then costs one pass over the coefficients.
    """

    def __init__(
        self,
        measured: MeasuredBrdf,
        model: str | Model,
        fit_params: Mapping[str, Value],
        *,
        kernels: bool = True,
        parallel: bool = True,
        prepare: bool = True,
        transfer: str = DEFAULT_TRANSFER,
        eps: float = EPS_REL,
        fit_error: float | None = None,
    ):
        self.measured = measured
        self.transfer = check_transfer(transfer)
        self._tkind = transfer_code(self.transfer)
        self.eps = check_eps(eps)
        self.model = _model(model)
        self.fit_params: Params = self.model.check(fit_params)
        self.parallel = bool(parallel)
        m = self.model
        c = np.asarray(measured.coefficients, np.float64)
        n = c.shape[0]
        self._c = np.ascontiguousarray(c.T)  # (3, N), a view for channel-major formats (MERL)
        self._valid = np.ascontiguousarray(np.broadcast_to(measured.valid, (n, 3)).T)
        s = np.asarray(measured.factors, np.float64)
        self._s = np.broadcast_to(s, (n, 3)).T  # (3, N), stride 0 where s is per channel
        if s.ndim < 2 or s.shape[0] == 1:  # per channel: (3, 1) for the kernels
            self._s_compact = np.ascontiguousarray(np.broadcast_to(s, (1, 3)).T)
        else:
            self._s_compact = np.ascontiguousarray(self._s)
        self._has_negative = bool(np.any((self._c < 0.0) & self._valid))
        wi, wo = measured.directions
        self._wi, self._wo = wi, wo
        self._x_fit = np.asarray(m.to_linear(self.fit_params), np.float64)
        self._fit_error = fit_error
        self._fast = None
        if kernels:
            from ._kernels import fast_model  # numba: compiled, or read from its cache

            self._fast = fast_model(m, wi, wo)
        self._last_fraction: tuple[Params, float] | None = None
        self._last_tau: tuple[Params, float] | None = None
        self._buffer: np.ndarray | None = None
        self._adopted: np.ndarray | None = None
        self._buffer_lock = threading.Lock()  # one caller at a time takes or returns the buffer
        if prepare:
            self.prepare()

    def prepare(self) -> EditSession:
        """Compute every cache now (rho(p_fit), the linear basis, the kernels' geometry)."""
        _ = self._resid, self._basis, self._W, self._energy, self._eps_rho, self._tau
        if self._fast is not None:
            self._fast.prepare()
        return self

    @cached_property
    def _eps_rho(self) -> np.ndarray:
        """eps_rho (3,) of the ratio and auto transfers (:func:`brdf_usd.transfer.eps_for`)."""
        return eps_for(self.model, self.fit_params, self.eps)

    @cached_property
    def _tau(self) -> float:
        """tau of the auto transfer, from the fit's log-metric error (estimated on the strided
        samples when not given, :meth:`_log_error`; :func:`brdf_usd.transfer.tau_for`)."""
        if self._tkind != AUTO:
            return TAU
        if self._fit_error is None:
            self._fit_error = self._log_error()
        return tau_for(self._fit_error)

    @cached_property
    def _strided(self) -> np.ndarray:
        """Indices of at most LOBE_SAMPLES measured samples, evenly strided."""
        any_valid = np.flatnonzero(self._valid.any(axis=0))
        if any_valid.size == 0:
            return any_valid
        return any_valid[np.linspace(0, any_valid.size - 1, min(LOBE_SAMPLES, any_valid.size),
                                     dtype=np.int64)]

    @cached_property
    def _lobe_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(wi, wo, energy (n, 3)) of the strided samples: where
        :func:`brdf_usd.transfer.lobe_change` is summed."""
        idx = self._strided
        with np.errstate(invalid="ignore", divide="ignore"):
            rho = np.abs(self._c[:, idx] / self._s[:, idx])
        energy = np.where(self._valid[:, idx] & np.isfinite(rho), rho * self._W[idx], 0.0).T
        return self._wi[idx], self._wo[idx], energy

    def _log_error(self, cutoff_deg: float = 80.0) -> float:
        """The fit's log-metric error (:func:`brdf_usd.fit.fit_errors`: its weights and
        cut-off) estimated on the strided samples, for an editor made without one."""
        idx = self._strided
        wi, wo = self._wi[idx], self._wo[idx]
        cut = math.cos(math.radians(cutoff_deg))
        keep = (wi[:, 2] >= cut) & (wo[:, 2] >= cut)
        w = np.asarray(self.measured.weights, np.float64)[idx][keep]
        with np.errstate(invalid="ignore", divide="ignore"):
            y = (self._c[:, idx] / self._s[:, idx]).T[keep]
        ok = self._valid[:, idx].T[keep] & np.isfinite(y) & (w[:, None] > 0)
        ci = wi[keep, 2][:, None]
        rf = self.model.evaluate(self.fit_params, wi[keep], wo[keep])
        r = np.log1p(ci * rf) - np.log1p(ci * np.clip(np.where(ok, y, 0.0), 0.0, None))
        wc = np.where(ok, w[:, None], 0.0)
        total = wc.sum(axis=0)
        if not np.any(total > 0):
            return math.inf
        per = np.where(total > 0, (wc * r * r).sum(axis=0) / np.where(total > 0, total, 1.0),
                       0.0)
        return float(math.sqrt(per.sum() / 3.0))

    def tau_for(self, params: Mapping[str, Value]) -> float:
        """The auto transfer's ``tau`` for an edit: the material's (:attr:`_tau`), shrunk by
        the edit's lobe change (:func:`brdf_usd.transfer.lobe_tau`); ``TAU`` for the other
        transfers, which do not use it."""
        if self._tkind != AUTO:
            return TAU
        p = self.edited(params)
        hit = self._last_tau
        if hit is not None and hit[0] == p:
            return hit[1]
        wi, wo, energy = self._lobe_samples
        lobe = lobe_change(self.model, self.fit_params, p, wi, wo, energy, self._eps_rho)
        tau = lobe_tau(self._tau, lobe)
        self._last_tau = (p, tau)
        return tau

    @cached_property
    def _W(self) -> np.ndarray:
        """Projected-solid-angle weights w cos_i cos_o (N,) of the clamped fraction."""
        wi, wo = self._wi, self._wo
        cos = np.clip(wi[:, 2], 0.0, None) * np.clip(wo[:, 2], 0.0, None)
        return np.ascontiguousarray(np.asarray(self.measured.weights, np.float64) * cos)

    @cached_property
    def _energy(self) -> float:
        """sum_k W_k |c_k| / s_k over the measured coefficients (with s > 0)."""
        ok = self._valid & (self._s > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return float(np.sum(np.where(ok, self._W * np.abs(self._c) / self._s, 0.0)))

    @cached_property
    def _resid(self) -> np.ndarray:
        """c - s rho(p_fit), (3, N): the fitted table, kept as the residual the edit adds to;
        unmeasured entries hold c itself (the kernels then output them without reading c)."""
        if self._fast is not None:
            s_rho = self._fast.scaled_rho(self, self.fit_params)
            if s_rho is not None:  # 0 where unmeasured, so the residual there is c itself
                return np.subtract(self._c, s_rho, out=s_rho)
        rho_fit = self.model.evaluate(self.fit_params, self._wi, self._wo).T
        return np.ascontiguousarray(np.where(self._valid, self._c - self._s * rho_fit, self._c))

    @cached_property
    def _basis(self) -> np.ndarray:
        """The model's linear basis at the fitted nonlinear parameters, (K, N)."""
        return self._basis_offset[0]

    @cached_property
    def _basis_offset(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(basis (K, N), offset (N,) or None where it is per channel): rho = basis x + offset."""
        basis, offset = self.model.linear_basis(self.fit_params, self._wi, self._wo)
        n = self._c.shape[1]
        offset = np.asarray(offset, np.float64)
        off = np.ascontiguousarray(np.broadcast_to(offset, (n,))) if offset.ndim <= 1 else None
        return np.ascontiguousarray(np.asarray(basis, np.float64).reshape(n, -1).T), off

    # -- parameters ---------------------------------------------------------------------------

    def edited(self, params: Mapping[str, Value]) -> Params:
        """Complete checked edited parameters: ``params`` over the fit."""
        return self.model.check(params, base=self.fit_params)

    def _linear_delta(self, p: Params) -> np.ndarray | None:
        """``x_edit - x_fit`` (K, 3) when ``p`` differs from the fit in linear parameters only."""
        m = self.model
        x = np.asarray(m.to_linear(p), np.float64)
        back = m.from_linear(self.fit_params, x)
        if all(_same(back[k], p[k], _SAME_RTOL) for k in p):
            return x - self._x_fit
        return None

    # -- the passes ---------------------------------------------------------------------------

    def _unclamped(self, p: Params):
        """(u (3, N), how: 'linear' with dx or 'full' with s rho(p_edit) (3, N)), numpy."""
        dx = self._linear_delta(p)
        if dx is not None:
            return self._c + self._s * (dx.T @ self._basis), ("linear", dx)
        rho = self.model.evaluate(p, self._wi, self._wo).T
        par = self._s * rho
        return self._resid + par, ("full", par)

    def _floor(self) -> np.ndarray | float:
        return np.minimum(self._c, 0.0) if self._has_negative else 0.0

    def _transferred(self, p: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T (3, N) the transferred coefficients, u = c + s (rho_edit - rho_fit), s rho_edit),
        numpy (:func:`brdf_usd.transfer.transfer`)."""
        u, (how, extra) = self._unclamped(p)
        if how == "linear":
            par = (self._c - self._resid) + (u - self._c)  # s rho_fit + s d_rho
        else:
            par = extra
        if self._tkind == ADDITIVE:
            return np.maximum(u, self._floor()), u, par
        fit = self._c - self._resid
        t = transfer(self._tkind, self._c, fit, par, self._s * self._eps_rho[:, None],
                     self.tau_for(p))
        return t, u, par

    def clamped_fraction(self, params: Mapping[str, Value]) -> float:
        """Fraction f of the measurement's energy by which the transfer departs from carrying
        the residual as it is: what the clamp removes under ``"additive"``, what the ratio and
        auto transfers rescale or shrink otherwise (module docstring); 0 for no edit."""
        p = self.edited(params)
        if self._last_fraction is not None and self._last_fraction[0] == p:
            return self._last_fraction[1]
        if p == self.fit_params:
            f = 0.0
        else:
            removed = self._removed(p)
            if self._energy > 0:
                f = min(1.0, removed / self._energy)
            else:
                f = 0.0 if removed <= 0 else 1.0
        self._last_fraction = (p, f)
        return f

    def _removed(self, p: Params) -> float:
        """sum_k W_k |T_k - u_k| / s_k over measured coefficients (T the transferred
        coefficient, u = c + s (rho_edit - rho_fit); for additive, the clamp's gap)."""
        if self._fast is not None:
            r = self._fast.removed(self, p, self._linear_delta(p))
            if r is not None:
                return r
        t, u, _ = self._transferred(p)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.where(self._valid, np.abs(t - u) * self._W / self._s, 0.0)
        return float(np.sum(r))

    def coefficients(self, params: Mapping[str, Value], blend: float | str = 0.0) -> np.ndarray:
        """The edited coefficients (N, 3) (a transposed channel-major array); see :meth:`apply`.

        Unmeasured entries hold the source's values. When nothing changes this is the source's
        own (read-only) coefficient array; otherwise a new array.
        """
        return self._coefficients(params, blend, None).T

    def _coefficients(self, params, blend, out: np.ndarray | None) -> np.ndarray:
        """The edited coefficients, channel-major (3, N); written into ``out`` where possible.

        ``out`` is an earlier result of this editor: every pass leaves the unmeasured
        coefficients as they are, so it already holds them (the colour pass relies on it)."""
        p = self.edited(params)
        b = check_blend(blend)
        if b == "auto":
            b = auto_blend(self.clamped_fraction(p))
        if p == self.fit_params and b == 0.0:
            return self._c
        if b == 1.0:
            par = self._s * self.model.evaluate(p, self._wi, self._wo).T
            return np.where(self._valid, par, self._c)
        if self._fast is not None:
            res = self._fast.apply(self, p, self._linear_delta(p), b, out, primed=out is not None)
            if res is not None:
                return res
        res, _, par = self._transferred(p)
        if b > 0.0:
            res = (1.0 - b) * res + b * par
        return np.where(self._valid, res, self._c)

    def apply(self, params: Mapping[str, Value], blend: float | str = 0.0) -> MeasuredBrdf:
        """The edited BRDF (same format and sampling; unmeasured coefficients untouched).

        Parameters
        ----------
        params : edited parameters; those not given keep their fitted values.
        blend : in [0, 1] (0 differential, 1 parametric) or ``"auto"`` (:func:`auto_blend`).
        """
        # The kernels write into a buffer kept between edits (a fresh 35 MB array costs its
        # page faults every time). A format may adopt the buffer as its table (MERL does); it
        # is then reused only once nothing refers to it any more (the result and every view
        # of it are gone: only this editor and getrefcount's argument hold it).
        with self._buffer_lock:  # threads editing at once each get their own buffer
            buf, self._buffer = self._buffer, None
            adopted, self._adopted = self._adopted, None
            if buf is None and adopted is not None and sys.getrefcount(adopted) == 2:
                adopted.flags.writeable = True
                buf = adopted
            del adopted
        res = self._coefficients(params, blend, buf)
        # the passes keep unmeasured coefficients as they are: the format may adopt the array
        result = self.measured.replace(res.T, merged=res is not self._c)
        if res is not self._c and res.base is None and res.shape == self._c.shape:
            with self._buffer_lock:
                if np.may_share_memory(result.coefficients, res):
                    self._adopted = res
                else:
                    self._buffer = res
        return result


__all__ = ["EditSession"]
