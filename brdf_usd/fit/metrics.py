"""The fit metrics ("log", Löw et al. 2012 E2; "l2", cosine-weighted) and the samples they run over.

The formulas are in :mod:`brdf_usd.fit`'s docstring; :func:`fit_errors` evaluates them for any
model and parameters.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterValueError, choices
from ..measured.base import MeasuredBrdf
from ..models import resolve
from ..models.base import Model

if TYPE_CHECKING:
    from .solver import _Problem

#: Metric names, in the order :attr:`Fit.errors` reports them.
METRICS = ("log", "l2")
#: Samples with theta_h below this (degrees) are always kept when subsampling: the peak (for a
#: MERL table, its innermost theta_h row, ~14,000 bins inside the cut-off).
PEAK_DEG = 0.02


@dataclass
class _Data:
    """Samples the metrics run over: directions, their geometry, measured rho, weights."""

    wi: np.ndarray  # (n, 3)
    wo: np.ndarray  # (n, 3)
    ci: np.ndarray  # (n,) cos theta_i
    co: np.ndarray  # (n,) cos theta_o
    ch: np.ndarray  # (n,) cos theta_h
    cd: np.ndarray  # (n,) cos theta_d = wi . h
    y: np.ndarray  # (n, 3) measured rho, clamped at 0, 0 where unmeasured
    w: np.ndarray  # (n, 3) metric weight w_k / (3 sum_k w_k) where measured, else 0

    def __len__(self) -> int:
        return self.y.shape[0]

    @property
    def geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.ci, self.co, self.ch, self.cd

    @property
    def log_measured(self) -> np.ndarray:
        """ln(1 + cos_i rho_m) (n, 3), computed once."""
        v = self.__dict__.get("_log_measured")
        if v is None:
            v = self.__dict__["_log_measured"] = np.log1p(self.ci[:, None] * self.y)
        return v

    @property
    def directions(self) -> tuple[np.ndarray, np.ndarray]:
        """(wi, wo) (n, 3), gathered once."""
        v = self.__dict__.get("_directions")
        if v is None:
            v = self.__dict__["_directions"] = (np.asarray(self.wi), np.asarray(self.wo))
        return v

    def take(self, idx: np.ndarray, scale: np.ndarray | None = None) -> _Data:
        w = self.w[idx] if scale is None else self.w[idx] * scale[:, None]
        return _Data(self.wi[idx], self.wo[idx], self.ci[idx], self.co[idx], self.ch[idx],
                     self.cd[idx], self.y[idx], w)


def _check_metric(metric: str) -> str:
    if metric not in METRICS:
        raise ParameterValueError(
            f"unknown fit metric {metric!r}; valid metrics: {choices(METRICS)}"
        )
    return metric


def _prepare(measured: MeasuredBrdf, cutoff_deg: float) -> _Data:
    """Every sample inside the cut-off with a measured channel and a positive weight."""
    try:
        cutoff = float(cutoff_deg)
    except (TypeError, ValueError):
        cutoff = float("nan")
    if not (0.0 < cutoff <= 90.0):
        raise ParameterValueError(
            f"fit cutoff_deg: {cutoff_deg!r} is not an angle in (0, 90] degrees"
        )
    from . import _kernels as _fit_kernels

    wi, wo = measured.directions
    cos_cut = np.cos(np.radians(cutoff)) if cutoff < 90.0 else 0.0
    weights = np.asarray(measured.weights, np.float64)
    idx, geo, y, w = _fit_kernels.prepare(
        wi, wo, weights, measured.valid, measured.coefficients, measured.factors, cos_cut
    )
    if idx.size == 0:
        where = measured.path or "measured BRDF"
        raise ParameterValueError(
            f"{where}: no measured samples inside the {cutoff:g} degree cut-off to fit"
        )
    w /= 3.0 * np.maximum(w.sum(axis=0, keepdims=True), 1e-300)
    return _Data(_Lazy(wi, idx), _Lazy(wo, idx), geo[0], geo[1], geo[2], geo[3], y, w)


class _Lazy:
    """``array[idx]``, gathered only when a model without a kernel needs the directions."""

    def __init__(self, array: np.ndarray, idx: np.ndarray):
        self.array, self.idx = array, idx

    def __getitem__(self, sel):
        return _Lazy(self.array, self.idx[sel])

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.array[self.idx], dtype=dtype)


# -- metrics ------------------------------------------------------------------------------


def _residuals(metric: str, rho: np.ndarray, d: _Data) -> np.ndarray:
    """Unweighted residuals (n, 3) of a metric."""
    if metric == "l2":
        return (rho - d.y) * np.sqrt(d.ci * d.co)[:, None]
    return np.log1p(d.ci[:, None] * rho) - d.log_measured


def _errors(rho: np.ndarray, d: _Data) -> dict[str, float]:
    return {m: float(np.sqrt(np.sum(d.w * _residuals(m, rho, d) ** 2))) for m in METRICS}


def _errors_fused(prob: _Problem, params: Mapping, d: _Data) -> dict[str, float]:
    """:func:`_errors` of the model at ``params`` in one fused pass (kernel models only)."""
    from . import _kernels as _fit_kernels

    b, o = prob.kernel(params, d.geometry, False)
    x = np.asarray(prob.model.to_linear(params), float)
    log_sum, l2_sum = _fit_kernels.error_sums(b, o, x, d.y, d.w, d.ci, d.co)
    return {"log": float(np.sqrt(log_sum)), "l2": float(np.sqrt(l2_sum))}


def fit_errors(
    measured: MeasuredBrdf, model: str | Model, params: Mapping, cutoff_deg: float = 80.0
) -> dict[str, float]:
    """Error of a model with given parameters against a measurement, under every metric.

    Parameters
    ----------
    measured : the measured BRDF.
    model : model name or :class:`~brdf_usd.models.base.Model`.
    params : model parameters (missing ones take their defaults).
    cutoff_deg : grazing cut-off: samples with theta_i or theta_o above it are left out.

    Returns
    -------
    dict from metric name (:data:`METRICS`) to error, as defined in this module's docstring.
    """
    m = resolve(model)
    p = m.check(params)
    d = _prepare(measured, cutoff_deg)
    return _errors(m.evaluate(p, np.asarray(d.wi), np.asarray(d.wo)), d)


__all__ = ["METRICS", "PEAK_DEG", "fit_errors"]
