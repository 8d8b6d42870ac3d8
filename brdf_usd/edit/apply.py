"""An edit on the measurement's own samples (``placement="keep"`` of :func:`brdf_usd.edit`),
and the fit it is made against read from a :class:`~brdf_usd.fit.Fit` or its dict: what the
front (:func:`brdf_usd.edit.edit`) and the re-placement of an RGL lobe edit
(:mod:`.replace`) both end with."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..errors import ParameterValueError
from ..measured.base import MeasuredBrdf
from ..models.base import Value
from .transfer import EPS_REL


def fit_parts(fit: Any) -> tuple[str, Mapping, float | None]:
    """(model, fitted parameters, log-metric error or None) of a fit: a
    :class:`~brdf_usd.fit.Fit` (any object with ``.model`` and ``.params``) or its
    ``to_dict()``; :class:`ParameterValueError` naming it otherwise."""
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
    errors = fit.get("errors") if isinstance(fit, Mapping) else getattr(fit, "errors", None)
    log_error = errors.get("log") if isinstance(errors, Mapping) else None
    return model, fit_params, log_error


def apply_kept(measured: MeasuredBrdf, fit: Any, params: Mapping[str, Value],
               blend: float | str = 0.0, transfer: str = "auto", eps: float = EPS_REL
               ) -> MeasuredBrdf:
    """The edited table on ``measured``'s own samples: an
    :class:`~brdf_usd.edit.EditSession` against ``fit`` (its log error sets the auto
    transfer's trust) applied at ``params`` and ``blend``."""
    from .session import EditSession

    model, fit_params, log_error = fit_parts(fit)
    return EditSession(measured, model, fit_params, prepare=False, transfer=transfer, eps=eps,
                       fit_error=log_error).apply(params, blend)


__all__ = ["apply_kept", "fit_parts"]
