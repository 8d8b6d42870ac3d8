"""The fit metrics ("log", Löw et al. 2012 E2; "l2", cosine-weighted) over the fit's samples
(:class:`~brdf_usd.fit.problem._Data`).

The formulas are in :mod:`brdf_usd.fit`'s docstring; :func:`fit_errors` evaluates them for any
model and parameters.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import ParameterValueError, choices
from ..measured.base import MeasuredBrdf
from ..models import resolve
from ..models.base import Model
from .problem import _Data, _prepare, _Problem

#: Metric names, in the order :attr:`Fit.errors` reports them.
METRICS = ("log", "l2")
#: Samples with theta_h below this (degrees) are always kept when subsampling: the peak (for a
#: MERL table, its innermost theta_h row, ~14,000 bins inside the cut-off).
PEAK_DEG = 0.02


def _check_metric(metric: str) -> str:
    if metric not in METRICS:
        raise ParameterValueError(
            f"unknown fit metric {metric!r}; valid metrics: {choices(METRICS)}"
        )
    return metric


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
