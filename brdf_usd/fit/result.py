"""The result of a fit, :class:`Fit`: the model, its parameters and its errors (JSON round trip)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from ..errors import ParameterValueError, choices
from ..models import MODELS
from .metrics import METRICS, _check_metric  # noqa: F401 (METRICS: named by the docstring)


@dataclass(frozen=True)
class Fit:
    """A fitted model.

    Attributes
    ----------
    model : model name (a key of ``brdf_usd.MODELS``).
    metric : the metric the fit minimised (one of :data:`METRICS`).
    params : the fitted parameters (colours as 3-tuples, scalars as floats).
    errors : the fit's error under every metric, by metric name.
    samples : number of samples the solver used (after cut-off and subsampling).
    seconds : wall time of the fit.
    measured_sha256 : hash of the measured file the fit was made on, when known.
    """

    model: str
    metric: str
    params: dict
    errors: dict[str, float]
    samples: int
    seconds: float
    measured_sha256: str | None = None

    def to_dict(self) -> dict:
        """JSON-ready dict (colours as lists)."""
        return {
            "model": self.model,
            "metric": self.metric,
            "params": {k: (list(v) if isinstance(v, tuple | list) else v)
                       for k, v in self.params.items()},
            "errors": {k: float(v) for k, v in self.errors.items()},
            "samples": int(self.samples),
            "seconds": float(self.seconds),
            "measured_sha256": self.measured_sha256,
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Fit:
        """Inverse of :meth:`to_dict`; parameters are checked against the model's spec."""
        missing = [k for k in ("model", "metric", "params") if k not in d]
        if missing:
            raise ParameterValueError(
                f"fit record: missing {choices(missing)}; a fit needs 'model', 'metric' and "
                f"'params'"
            )
        model = MODELS[d["model"]]
        metric = _check_metric(d["metric"])
        params = model.check(d["params"])
        return cls(
            model=model.name,
            metric=metric,
            params=params,
            errors={k: float(v) for k, v in d.get("errors", {}).items()},
            samples=int(d.get("samples", 0)),
            seconds=float(d.get("seconds", 0.0)),
            measured_sha256=d.get("measured_sha256"),
        )


__all__ = ["Fit"]
