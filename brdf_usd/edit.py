"""The differential edit of a measured BRDF, the large-edit blend, and edit deltas for USD.

The edit
--------
With the fitted parameters ``p_fit``, the edited ones ``p_edit`` and a measured BRDF in its own
basis (coefficients ``c``, factors ``s``, sample directions, see
:mod:`brdf_usd.measured.base`), every *measured* coefficient becomes the residual transfer
(:mod:`brdf_usd.transfer`) of ``c`` from ``f = s rho(p_fit)`` to ``e = s rho(p_edit)``::

    d = T(c, f, e)        # "auto" (default), "ratio" or "additive" (max(min(c, 0), c + e - f))

Unmeasured coefficients (``valid`` False) are never touched. The additive transfer of the
method clamps at ``min(0, c)`` rather than 0: an edit never creates a negative coefficient,
and coefficients that are already negative in the source (measurement noise, as in some RGL
files) keep their value unless the edit raises them. The ratio and auto transfers never make a
positive coefficient zero or negative. ``p_edit == p_fit`` (with no blend) returns a
bit-identical table under every transfer.

Large edits
-----------
Where the model changes a lot, the measured residual carries the edit less faithfully: the
additive transfer clamps it away, the ratio transfer rescales it by large factors, the auto
transfer shrinks it. The result is blended toward the parametric table ``s rho(p_edit)`` on the
measured coefficients::

    result = (1 - b) * d + b * s * rho(p_edit)              # b = 0 differential, 1 parametric

``blend="auto"`` picks ``b = auto_blend(f)`` from the fraction ``f``
(:meth:`Editor.clamped_fraction`) of the measurement's energy by which the transfer departs from
carrying the residual as it is, ``u = c + e - f``: for additive, the energy the clamp removes;
for ratio and auto, what they rescale or shrink. Both energies are measured with the
projected-solid-angle weight ``W_k = w_k cos_i cos_o`` (the measure of directional albedo) in
BRDF units, summed over the measured coefficients and channels::

    f = sum_k W_k |d_k - u_k| / s_k  /  sum_k W_k |c_k| / s_k
    b = clip((f - AUTO_BLEND_START) / (AUTO_BLEND_FULL - AUTO_BLEND_START), 0, 1)

so an edit that the transfer carries unchanged gives ``b = 0``, and ``b`` grows monotonically
with what the transfer changes. For scale, on MERL materials rebuilt from their neural fits
(``../shared/tools/nbrdf_to_merl.py``) with their GGX log fits, under the additive transfer:
roughness x0.8 clamps f <= 0.02 (b = 0) for gold-metallic-paint, blue-metallic-paint,
alum-bronze and red-plastic; x0.5 clamps 0.12, 0.16, 0.14 and 0.003 (b = 0.42, 0.60, 0.54, 0).
``usdbrdf bench --area method`` measures what the blend does against real sibling materials.

Speed
-----
:class:`Editor` caches what does not change between edits: the coefficients in channel-major
layout, factors, the fitted table as the residual ``c - s rho(p_fit)``, the projected weights,
and the model's linear basis at the fitted nonlinear parameters. An edit of the model's linear
(colour) parameters only is ``c + s * sum_k basis_k (x_edit - x_fit)_k``, without evaluating the
model. Hot loops run in numba kernels (:mod:`brdf_usd._edit_kernels`, loaded on first use):
colour-only edits for every model, full edits for GGX, Ashikhmin-Shirley and ABC; full edits
of any other model use the same formulas in numpy (one model evaluation per edit, as the fitted
table is cached). float64 throughout: a float32 basis saved under 7% of a colour edit (the
passes are memory-bound), not worth its rounding.

Edit deltas (USD ``BrdfEditAPI``)
---------------------------------
:func:`edit_deltas` stores an edit against the fit it was made on, each parameter in its own
edit space: scalars in ``"linear"`` space as differences, in ``"log"`` space as ``ln(edited /
base)`` (roughness x0.5 stays x0.5 on a new fit); colours in ``"perceptual"`` space as
``(dhue_deg, dsaturation, dlightness)`` offsets (:func:`brdf_usd.colour.hsl_offsets`).
:func:`apply_deltas` applies them to a (possibly new) base and raises
:class:`~brdf_usd.errors.ParameterValueError` naming the parameter when the result leaves its
bounds (scalars are never clipped, so a validation step can report it). A colour offset is a
perceptual edit: its hue offset must stay within +-360 degrees and its chroma offset within
+-1 (:data:`MAX_HUE_OFFSET`, :data:`MAX_CHROMA_OFFSET`), its lightness within the greys inside
the bounds (else the same error), while chroma that a hue rotation or saturation offset pushes
out of gamut is reduced at constant hue and lightness, as :func:`brdf_usd.colour.adjust` does
(an in-gamut edited colour round-trips exactly, so
``apply_deltas(base, edit_deltas(base, edited)) == edited``).
"""

from __future__ import annotations

import math
import sys
import threading
import types
from collections.abc import Mapping
from functools import cached_property
from typing import Any

import numpy as np

from .errors import ParameterValueError, UnknownParameterError, choices
from .measured.base import MeasuredBrdf
from .models import MODELS
from .models.base import Model, Params, Value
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

#: Clamped fraction at which ``blend="auto"`` starts to blend toward the parametric result.
AUTO_BLEND_START = 0.02
#: Clamped fraction at which ``blend="auto"`` is fully parametric.
AUTO_BLEND_FULL = 0.25
#: Parameters that differ from the fit by less than this (relative) count as unchanged when
#: deciding whether an edit touches only the linear (colour) parameters.
_SAME_RTOL = 1e-12
#: Values within this relative distance of a bound are put on it by :func:`apply_deltas`
#: (rounding of the log and colour-space round trips).
_BOUND_SNAP = 1e-9
#: The largest hue offset (degrees) and chroma offset a colour delta may hold: a full turn, and
#: the whole Oklab lightness scale (sRGB chroma stays below ~0.33), so that absurd offsets
#: (1e308) are refused rather than stored.
MAX_HUE_OFFSET = 360.0
MAX_CHROMA_OFFSET = 1.0


# -- blend ------------------------------------------------------------------------------------


def auto_blend(clamped_fraction: float) -> float:
    """The blend ``b`` of ``blend="auto"`` for a clamped fraction (module docstring)."""
    f = float(clamped_fraction)
    if math.isnan(f):
        raise ParameterValueError("clamped fraction is NaN")
    b = (f - AUTO_BLEND_START) / (AUTO_BLEND_FULL - AUTO_BLEND_START)
    return float(min(1.0, max(0.0, b)))


def check_blend(blend: Any) -> float | str:
    """``blend`` as a float in [0, 1] or ``"auto"``; :class:`ParameterValueError` otherwise."""
    if isinstance(blend, str):
        text = blend.strip().lower()
        if text == "auto":
            return "auto"
        try:
            value = float(text)
        except ValueError:
            raise ParameterValueError(
                f"blend {blend!r}: expected 'auto' or a number in [0, 1]"
            ) from None
    elif isinstance(blend, (bool, np.bool_)) or not isinstance(blend, (int, float, np.number)):
        raise ParameterValueError(f"blend {blend!r}: expected 'auto' or a number in [0, 1]")
    else:
        value = float(blend)
    if not (0.0 <= value <= 1.0):  # also rejects NaN
        raise ParameterValueError(f"blend {blend!r}: must be 'auto' or a number in [0, 1]")
    return value


def _model(model: str | Model) -> Model:
    return model if isinstance(model, Model) else MODELS[model]


def _same(a: Value, b: Value, rtol: float = 0.0) -> bool:
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= rtol * np.abs(b)))


# -- the editor -------------------------------------------------------------------------------


class Editor:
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
            try:
                from . import _edit_kernels
            except ImportError:  # numba missing: the numpy formulas do the same work
                _edit_kernels = None
            if _edit_kernels is not None:
                self._fast = _edit_kernels.fast_model(m, wi, wo)
        self._last_fraction: tuple[Params, float] | None = None
        self._last_tau: tuple[Params, float] | None = None
        self._buffer: np.ndarray | None = None
        self._adopted: np.ndarray | None = None
        self._buffer_lock = threading.Lock()  # one caller at a time takes or returns the buffer
        if prepare:
            self.prepare()

    def prepare(self) -> Editor:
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


def edit(
    measured: MeasuredBrdf,
    fit: Any,
    params: Mapping[str, Value],
    blend: float | str = 0.0,
    transfer: str = DEFAULT_TRANSFER,
    eps: float = EPS_REL,
) -> MeasuredBrdf:
    """Edit a measured BRDF differentially against its fit (the package's ``brdf_usd.edit``).

    Parameters
    ----------
    measured : the measured BRDF.
    fit : a :class:`brdf_usd.fit.Fit` (any object with ``.model`` and ``.params``) or its
        ``to_dict()``.
    params : the edited parameters; those not given keep their fitted values.
    blend : in [0, 1] or ``"auto"``; see the module docstring.
    transfer : ``"auto"`` (default), ``"ratio"`` or ``"additive"`` (:mod:`brdf_usd.transfer`).
    eps : the ratio's regulariser, relative to the fit's albedo (:data:`EPS_REL`).

    Returns
    -------
    A new measured BRDF of the same format; ``measured`` is not modified.
    """
    try:
        if isinstance(fit, Mapping):  # Fit.to_dict(), e.g. read back from JSON
            model, fit_params = fit["model"], fit["params"]
        else:
            model, fit_params = fit.model, fit.params
    except (AttributeError, KeyError, TypeError):
        raise ParameterValueError(
            f"fit {fit!r}: expected a Fit (with .model and .params, e.g. from brdf_usd.fit()) "
            "or its to_dict()"
        ) from None
    check_blend(blend)
    errors = fit.get("errors") if isinstance(fit, Mapping) else getattr(fit, "errors", None)
    log_error = errors.get("log") if isinstance(errors, Mapping) else None
    return Editor(measured, model, fit_params, prepare=False, transfer=transfer, eps=eps,
                  fit_error=log_error).apply(params, blend)


# -- edit deltas ------------------------------------------------------------------------------


def _colour_bounds(spec) -> tuple[float, float]:
    lo, hi = spec.bounds
    return max(0.0, float(lo)), float(hi)


def edit_deltas(
    model: str | Model, base_params: Mapping[str, Value], edited_params: Mapping[str, Value]
) -> dict[str, Value]:
    """The edit as deltas in each parameter's edit space, for the parameters that changed.

    ``"linear"``: ``edited - base``; ``"log"``: ``ln(edited / base)``; ``"perceptual"``
    colours: ``(dhue_deg, dsaturation, dlightness)`` (:func:`brdf_usd.colour.hsl_offsets`).
    Colour parameters in a linear or log space get per-channel 3-tuples. Parameters equal to
    their base value are left out (a missing delta is 0). ``edited_params`` may be partial.
    """
    m = _model(model)
    base = m.check(base_params)
    edited = m.check(edited_params, base=base)
    out: dict[str, Value] = {}
    for spec in m.parameters:
        b, e = base[spec.name], edited[spec.name]
        if b == e:
            continue
        out[spec.name] = _delta(m, spec, b, e)
    return out


def _delta(m: Model, spec, b: Value, e: Value) -> Value:
    bv = np.atleast_1d(np.asarray(b, np.float64))
    ev = np.atleast_1d(np.asarray(e, np.float64))
    if spec.space == "perceptual" and spec.kind == "colour":
        from .colour import hsl_offsets

        return tuple(float(v) for v in hsl_offsets(bv, ev))
    if spec.space == "log":
        if np.any(bv <= 0) or np.any(ev <= 0):
            raise ParameterValueError(
                f"{m.name} parameter {spec.name!r}: a log-space delta needs positive values, "
                f"got base {b!r} and edited {e!r}"
            )
        d = np.log(ev / bv)
    else:
        d = ev - bv
    return tuple(float(v) for v in d) if spec.kind == "colour" else float(d[0])


def apply_deltas(
    model: str | Model, base_params: Mapping[str, Value], deltas: Mapping[str, Any]
) -> Params:
    """Edited parameters = base + deltas (each in its parameter's edit space).

    Raises
    ------
    UnknownParameterError : a delta names no parameter of the model (the valid ones listed).
    ParameterValueError : a delta is malformed, or the result is outside the parameter's
        bounds (named, with the base and the delta); results within 1e-9 (relative) of a bound
        are put on it. Colours: the lightness must stay within the in-bounds greys; chroma out
        of gamut is reduced (module docstring).
    """
    m = _model(model)
    base = m.check(base_params)
    out = dict(base)
    for name, delta in deltas.items():
        if name not in m.by_name:
            raise UnknownParameterError(
                f"edit delta for {name!r}: model {m.name!r} has no such parameter; valid "
                f"parameters: {choices(m.names)}"
            )
        spec = m.by_name[name]
        value = _apply_one(m, spec, base[name], delta)
        try:
            out[name] = spec.check(value, m.name)
        except ParameterValueError as exc:
            raise ParameterValueError(
                f"{exc} (base {_fmt(base[name])} with edit delta {_fmt(delta)})"
            ) from None
    return out


def _fmt(v: Any) -> str:
    try:
        return ",".join(f"{x:g}" for x in np.atleast_1d(np.asarray(v, np.float64)))
    except (TypeError, ValueError):
        return repr(v)


def _apply_one(m: Model, spec, b: Value, delta: Any) -> np.ndarray:
    where = f"{m.name} parameter {spec.name!r}"
    perceptual = spec.space == "perceptual" and spec.kind == "colour"
    want = 3 if (perceptual or spec.kind == "colour") else 1
    try:
        d = np.asarray(delta, np.float64).ravel()
    except (TypeError, ValueError):
        d = np.array([])
    if spec.kind == "colour" and not perceptual and d.size == 1:
        d = np.repeat(d, 3)
    if d.size != want or not np.all(np.isfinite(d)):
        shape = "(dhue_deg, dsaturation, dlightness)" if perceptual else (
            "3 floats" if want == 3 else "one float")
        raise ParameterValueError(f"{where}: edit delta {delta!r} is not {shape} (finite)")
    bv = np.asarray(b, np.float64)
    if perceptual:
        from .colour import adjust, lightness_range, rgb_to_lch

        for value, limit, what in ((d[0], MAX_HUE_OFFSET, "hue offset (degrees)"),
                                   (d[1], MAX_CHROMA_OFFSET, "saturation (chroma) offset")):
            if abs(value) > limit:
                raise ParameterValueError(
                    f"{where}: {what} {value:g} is outside [{-limit:g}, {limit:g}]")
        bounds = _colour_bounds(spec)
        lo_l, hi_l = lightness_range(bounds)
        light = float(rgb_to_lch(bv)[0]) + d[2]
        if not (lo_l - _BOUND_SNAP <= light <= hi_l + _BOUND_SNAP):
            raise ParameterValueError(
                f"{where}: base {_fmt(b)} with edit delta {_fmt(delta)} has Oklab lightness "
                f"{light:.6g}, outside [{lo_l:.6g}, {hi_l:.6g}] (the greys inside its bounds "
                f"[{spec.bounds[0]}, {spec.bounds[1]}])"
            )
        v = adjust(bv, hue=d[0], saturation=d[1], lightness=d[2], bounds=bounds, gamut="map")
    elif spec.space == "log":
        v = bv * np.exp(d if spec.kind == "colour" else d[0])
    else:
        v = bv + (d if spec.kind == "colour" else d[0])
    lo, hi = spec.bounds
    tol = _BOUND_SNAP * max(1.0, abs(lo), abs(hi))
    v = np.where(np.abs(v - lo) <= tol, lo, v)
    v = np.where(np.abs(v - hi) <= tol, hi, v)
    return v


class _CallableModule(types.ModuleType):
    """``brdf_usd.edit`` is both this module and the front function :func:`edit`: importing the
    submodule makes the package attribute the module, so the module forwards calls to
    :func:`edit` and ``brdf_usd.edit(measured, fit, params)`` works either way."""

    def __call__(self, measured, fit, params, blend=0.0, transfer=DEFAULT_TRANSFER,
                 eps=EPS_REL):
        return edit(measured, fit, params, blend, transfer, eps)


sys.modules[__name__].__class__ = _CallableModule

__all__ = [
    "AUTO_BLEND_FULL",
    "AUTO_BLEND_START",
    "Editor",
    "apply_deltas",
    "auto_blend",
    "check_blend",
    "edit",
    "edit_deltas",
]
