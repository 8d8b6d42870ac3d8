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
from .arrays import EditArrays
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
    shape_params,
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
        fast = None
        if kernels:
            from ._kernels import fast_model  # numba: compiled, or read from its cache

            wi, wo = measured.directions
            fast = fast_model(self.model, wi, wo, self.parallel, self._tkind)
        self._fast = fast
        #: The arrays both paths read (:class:`~brdf_usd.edit.arrays.EditArrays`).
        self.arrays = EditArrays(measured, self.model, self.fit_params, self.eps, fast)
        self._fit_error = fit_error
        self._last_fraction: tuple[Params, float] | None = None
        self._last_q: tuple[Params, np.ndarray] | None = None
        self._buffer: np.ndarray | None = None
        self._adopted: np.ndarray | None = None
        self._buffer_lock = threading.Lock()  # one caller at a time takes or returns the buffer
        if prepare:
            self.prepare()

    def prepare(self) -> EditSession:
        """Compute every cache now (rho(p_fit), the linear basis, the kernels' geometry)."""
        self.arrays.prepare()
        _ = self._tau
        return self

    @property
    def eps_rho(self) -> np.ndarray:
        """eps_rho (3,) of the ratio and auto transfers (:func:`brdf_usd.edit.transfer.eps_for`)."""
        return self.arrays.eps_rho

    @cached_property
    def _tau(self) -> float:
        """tau of the auto transfer, from the fit's log-metric error (estimated on the strided
        samples when not given, :meth:`_log_error`; :func:`brdf_usd.edit.transfer.tau_for`)."""
        if self._tkind != AUTO:
            return TAU
        if self._fit_error is None:
            self._fit_error = self._log_error()
        return tau_for(self._fit_error)

    @cached_property
    def _strided(self) -> np.ndarray:
        """Indices of at most LOBE_SAMPLES measured samples, evenly strided."""
        a = self.arrays
        any_valid = np.flatnonzero(a.valid.any(axis=0))
        if any_valid.size == 0:
            return any_valid
        return any_valid[np.linspace(0, any_valid.size - 1, min(LOBE_SAMPLES, any_valid.size),
                                     dtype=np.int64)]

    def _log_error(self, cutoff_deg: float = 80.0) -> float:
        """The fit's log-metric error (:func:`brdf_usd.fit.fit_errors`: its weights and
        cut-off) estimated on the strided samples, for an editor made without one."""
        a = self.arrays
        idx = self._strided
        wi, wo = a.wi[idx], a.wo[idx]
        cut = math.cos(math.radians(cutoff_deg))
        keep = (wi[:, 2] >= cut) & (wo[:, 2] >= cut)
        w = np.asarray(self.measured.weights, np.float64)[idx][keep]
        with np.errstate(invalid="ignore", divide="ignore"):
            y = (a.c[:, idx] / a.s[:, idx]).T[keep]
        ok = a.valid[:, idx].T[keep] & np.isfinite(y) & (w[:, None] > 0)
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
        """The auto transfer's ``tau`` for an edit: the material's (:attr:`_tau`; the same for
        every edit: the trust shrinks with the model's colour change, sample by sample, never
        with the lobe change); ``TAU`` for the other transfers, which do not use it."""
        return self._tau if self._tkind == AUTO else TAU

    # -- energy -------------------------------------------------------------------------------

    @property
    def renormalises(self) -> bool:
        """Whether the edits are renormalised (:mod:`brdf_usd.edit.energy`): the auto transfer."""
        return self._tkind == AUTO

    @cached_property
    def _renormaliser(self):
        from .energy import Renormaliser

        a = self.arrays
        return Renormaliser(a.wi, a.wo, a.valid, kernels=self._fast is not None,
                            parallel=self.parallel)

    @cached_property
    def _energy_samples(self):
        """The strided samples of the lobe's energy: (wi, wo, s (3, n), their
        :class:`~brdf_usd.edit.energy.LobeEnergy`)."""
        from .energy import LobeEnergy

        a = self.arrays
        idx = self._strided
        wi = np.ascontiguousarray(a.wi[idx])
        wo = np.ascontiguousarray(a.wo[idx])
        c = np.ascontiguousarray(a.c[:, idx])
        s = np.ascontiguousarray(a.s[:, idx])
        return wi, wo, s, LobeEnergy(wi, wo, a.weights[idx], s, a.valid[:, idx], c,
                                     c - a.residual[:, idx], kernels=self._fast is not None)

    def energy_factors(self, params: Mapping[str, Value]) -> np.ndarray | None:
        """The energy factor table (ROWS, 3) of an edit, q then p
        (:func:`brdf_usd.edit.energy.compose`): the reciprocal factors that keep its energy
        (:mod:`brdf_usd.edit.energy`); None where nothing is renormalised (a transfer other
        than auto, no edit, or on a format without incident slices an edit of colours only).
        The previews multiply by the same factors."""
        p = self.edited(params)
        if not self._renormalised(p):
            return None
        if self._slices is None:
            return self._factors(p)
        return self._factors(p, self._unscaled(p))

    @cached_property
    def _slices(self):
        """The elevations of the measurement's incident slices
        (:attr:`MeasuredBrdf.incident_slices`) or None."""
        return self.measured.incident_slices

    def _renormalised(self, p: Params) -> bool:
        """Whether an edit is renormalised: auto, with any parameter changed where the format
        has incident slices (the energy is kept slice by slice), else with a lobe
        (nonlinear) parameter changed (the colour-only pass stays one pass)."""
        if not self.renormalises or p == self.fit_params:
            return False
        if self._slices is not None:
            return True
        return shape_params(self.model, self.fit_params, p) != self.fit_params

    def _unscaled(self, p: Params) -> np.ndarray:
        """The transferred coefficients (3, N) before the energy factors and the blend."""
        a = self.arrays
        if self._fast is not None:
            res = self._fast.apply(a, p, self._linear_delta(p), 0.0, self._tkind,
                                   self.tau_for(p), None, primed=False)
            if res is not None:
                return res
        res, _, _ = self._transferred(p)
        return np.where(a.valid, res, a.c)

    def _factors(self, p: Params, table: np.ndarray | None = None) -> np.ndarray:
        """The energy factor table (:func:`~.energy.compose`) of an edit (cached for the last
        edit): on a format with incident slices, the transferred ``table`` (3, N) brought to
        :func:`~.energy.slice_target` slice by slice; otherwise the lobe change's energy,
        :class:`~.energy.LobeEnergy` on the strided samples alone."""
        hit = self._last_q
        if hit is not None and hit[0] == p:
            return hit[1]
        shape = shape_params(self.model, self.fit_params, p)
        if self._slices is not None:
            k = self._slice_factors(p, shape, table)
        else:
            wi, wo, s, lobe = self._energy_samples
            k = lobe.factors(self._sample_rho(shape, wi, wo) * s, self.arrays.eps_rho)
        self._last_q = (p, k)
        return k

    @cached_property
    def _slice_quadrature(self):
        """(theta (n,), wi, wo, w, A_c (n, 3)): the incident slices' elevations, the
        hemisphere quadrature at them (:func:`brdf_usd.physics.hemisphere_quadrature`) and the
        measurement's directional albedo there (through its own reconstruction)."""
        from ..physics import hemisphere_quadrature, measured_albedo

        theta = np.clip(np.asarray(self._slices, np.float64), 0.0, 0.5 * math.pi)
        wi, wo, w = hemisphere_quadrature(theta)
        return theta, np.broadcast_to(wi, wo.shape), wo, w, measured_albedo(self.measured, theta)

    def _slice_factors(self, p: Params, shape: Params, table: np.ndarray) -> np.ndarray:
        """The factor table with which every incident slice of ``table`` (3, N) reflects the
        energy of :func:`~.energy.slice_target`: the measurement's, the table's and the
        models' directional albedos by one quadrature (that of the verdict), the table's
        through its own reconstruction. The energy the edit gains or loses over all slices
        is taken where the table's energy is (:func:`~.energy.peak_factors`), what each slice
        still departs from its target by :func:`~.energy.balance`."""
        from ..physics import model_albedo
        from .energy import (
            NODES,
            compose,
            energy_weights,
            node_energies,
            peak_factors,
            sample_energies,
            slice_balance,
            slice_target,
        )

        theta, wi, wo, w, ac = self._slice_quadrature
        rho = None if self._fast is None else self._fast.rho_at  # the edit's own kernel
        af, ae, aes = (model_albedo(self.model, x, theta, rho)
                       for x in (self.fit_params, p, shape))
        target = slice_target(ac, af, ae, aes)
        unscaled = self.measured.replace(np.array(table.T))
        have = (np.clip(np.nan_to_num(np.asarray(unscaled.evaluate(wi, wo), np.float64)), 0.0,
                        None) * w[..., None]).sum(axis=1)  # (n, 3): each slice as transferred
        change = np.where(np.isfinite(target), target, have).sum(axis=0) / have.sum(axis=0)
        # p on the samples' own energies (projected-solid-angle weights, as LobeEnergy)
        a = self.arrays
        e = np.maximum(sample_energies(energy_weights(a.weights, a.s, a.valid), table), 0.0)
        r = self._renormaliser
        hh = (r.jh, r.th)  # the samples' theta_h nodes, cached with the renormaliser
        pk = compose(p=peak_factors(node_energies(e.T, hh), node_energies(a.weights, hh),
                                    e.sum(axis=1) * change))
        # the balance reads the table as scaled sample by sample and reconstructed, since p
        # varies within the reconstruction's cells near a sharp peak
        scaled = self.measured.replace(r.scale(table, pk).T)
        return compose(slice_balance(scaled, theta, target), pk[NODES:])

    def _sample_rho(self, p: Params, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """rho(p) (3, n) at the strided samples (by the kernels where the model has one)."""
        if self._fast is not None:
            rho = self._fast.rho_at(p, wi, wo)
            if rho is not None:
                return rho
        return self.model.evaluate(p, wi, wo).T

    # -- parameters ---------------------------------------------------------------------------

    def edited(self, params: Mapping[str, Value]) -> Params:
        """Complete checked edited parameters: ``params`` over the fit."""
        return self.model.check(params, base=self.fit_params)

    def _linear_delta(self, p: Params) -> np.ndarray | None:
        """``x_edit - x_fit`` (K, 3) when ``p`` differs from the fit in linear parameters only."""
        a = self.arrays
        m = self.model
        x = np.asarray(m.to_linear(p), np.float64)
        back = m.from_linear(self.fit_params, x)
        if all(_same(back[k], p[k], _SAME_RTOL) for k in p):
            return x - a.x_fit
        return None

    # -- the passes ---------------------------------------------------------------------------

    def _unclamped(self, p: Params):
        """(u (3, N), how: 'linear' with dx or 'full' with s rho(p_edit) (3, N)), numpy."""
        a = self.arrays
        dx = self._linear_delta(p)
        if dx is not None:
            return a.c + a.s * (dx.T @ a.basis), ("linear", dx)
        rho = self.model.evaluate(p, a.wi, a.wo).T
        par = a.s * rho
        return a.residual + par, ("full", par)

    def _floor(self) -> np.ndarray | float:
        a = self.arrays
        return np.minimum(a.c, 0.0) if a.has_negative else 0.0

    def _transferred(self, p: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T (3, N) the transferred coefficients, u = c + s (rho_edit - rho_fit), s rho_edit),
        numpy (:func:`brdf_usd.edit.transfer.transfer`)."""
        a = self.arrays
        u, (how, extra) = self._unclamped(p)
        if how == "linear":
            par = (a.c - a.residual) + (u - a.c)  # s rho_fit + s d_rho
        else:
            par = extra
        if self._tkind == ADDITIVE:
            return np.maximum(u, self._floor()), u, par
        fit = a.c - a.residual
        if how == "linear":
            shape = fit  # a colour-only edit keeps the lobe
        else:
            shape = a.s * self.model.evaluate(shape_params(self.model, self.fit_params, p),
                                              a.wi, a.wo).T
        t = transfer(self._tkind, a.c, fit, par, a.s * a.eps_rho[:, None], self.tau_for(p),
                     shape)
        return t, u, par

    def clamped_fraction(self, params: Mapping[str, Value]) -> float:
        """Fraction f of the measurement's energy by which the transfer departs from carrying
        the residual as it is: what the clamp removes under ``"additive"``, what the ratio and
        auto transfers rescale or shrink otherwise (module docstring); 0 for no edit."""
        a = self.arrays
        p = self.edited(params)
        if self._last_fraction is not None and self._last_fraction[0] == p:
            return self._last_fraction[1]
        if p == self.fit_params:
            f = 0.0
        else:
            removed = self._removed(p)
            if a.energy > 0:
                f = min(1.0, removed / a.energy)
            else:
                f = 0.0 if removed <= 0 else 1.0
        self._last_fraction = (p, f)
        return f

    def _removed(self, p: Params) -> float:
        """sum_k W_k |T_k - u_k| / s_k over measured coefficients (T the transferred
        coefficient, u = c + s (rho_edit - rho_fit); for additive, the clamp's gap)."""
        a = self.arrays
        if self._fast is not None:
            r = self._fast.removed(a, p, self._linear_delta(p), self._tkind, self.tau_for(p))
            if r is not None:
                return r
        t, u, _ = self._transferred(p)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.where(a.valid, np.abs(t - u) * a.weights / a.s, 0.0)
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
        a = self.arrays
        p = self.edited(params)
        b = check_blend(blend)
        if b == "auto":
            b = auto_blend(self.clamped_fraction(p))
        if p == self.fit_params and b == 0.0:
            return a.c
        if b == 1.0:
            par = self._fast.scaled_rho(a, p) if self._fast is not None else None
            if par is None:
                par = a.s * self.model.evaluate(p, a.wi, a.wo).T
            return np.where(a.valid, par, a.c)
        renorm = self._renormalised(p)
        res = None
        if self._fast is not None:
            # renormalised: the transfer first, the energy factors, then the blend
            res = self._fast.apply(a, p, self._linear_delta(p), 0.0 if renorm else b,
                                   self._tkind, self.tau_for(p), out, primed=out is not None)
            if res is not None and not renorm:
                return res
        par = None
        if res is None:
            res, _, par = self._transferred(p)
            res = np.where(a.valid, res, a.c)
            if not renorm:
                return np.where(a.valid, (1.0 - b) * res + b * par, a.c) if b > 0.0 else res
        if renorm:
            res = self._renormaliser.scale(res, self._factors(p, res), out=res)
        if b > 0.0:
            if par is None:
                par = self._fast.scaled_rho(a, p) if self._fast is not None else None
            if par is None:
                par = a.s * self.model.evaluate(p, a.wi, a.wo).T
            res = np.where(a.valid, (1.0 - b) * res + b * par, a.c)
        return res

    def apply(self, params: Mapping[str, Value], blend: float | str = 0.0) -> MeasuredBrdf:
        """The edited BRDF (same format and sampling; unmeasured coefficients untouched).

        Parameters
        ----------
        params : edited parameters; those not given keep their fitted values.
        blend : in [0, 1] (0 differential, 1 parametric) or ``"auto"`` (:func:`auto_blend`).
        """
        a = self.arrays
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
        result = self.measured.replace(res.T, merged=res is not a.c)
        if res is not a.c and res.base is None and res.shape == a.c.shape:
            with self._buffer_lock:
                if np.may_share_memory(result.coefficients, res):
                    self._adopted = res
                else:
                    self._buffer = res
        return result


__all__ = ["EditSession"]
