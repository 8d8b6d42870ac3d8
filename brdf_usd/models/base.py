"""Parameter spec and the model interface shared by every analytic BRDF model."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..errors import ParameterValueError, UnknownParameterError, choices

Value = float | tuple[float, float, float]
Params = dict[str, Value]


@dataclass(frozen=True)
class Parameter:
    """One model parameter.

    Attributes
    ----------
    name : parameter name as used in the API, the CLI and USD (``brdf:fit:<model>:<name>``).
    kind : ``"colour"`` (3 linear Rec.709 floats) or ``"scalar"``.
    bounds : inclusive (low, high) for every component.
    default : value used when a parameter is not given.
    space : where distances, sliders and edit deltas live: ``"linear"`` (additive),
        ``"log"`` (multiplicative, for roughness-like parameters) or ``"perceptual"``
        (colours: hue/saturation/lightness offsets, see :mod:`brdf_usd.colour`).
    doc : one line for ``--help`` and the editor.
    """

    name: str
    kind: Literal["colour", "scalar"]
    bounds: tuple[float, float]
    default: Value
    space: Literal["linear", "log", "perceptual"] = "linear"
    doc: str = ""

    @property
    def size(self) -> int:
        """Number of floats: 3 for a colour, 1 for a scalar."""
        return 3 if self.kind == "colour" else 1

    def check(self, value, model: str = "") -> Value:
        """``value`` as a float or a 3-tuple; :class:`ParameterValueError` names the parameter."""
        where = f"{model} parameter {self.name!r}" if model else f"parameter {self.name!r}"
        try:
            arr = np.asarray(value, dtype=np.float64).ravel()
        except (TypeError, ValueError):
            raise ParameterValueError(f"{where}: {value!r} is not a number") from None
        if self.kind == "colour" and arr.size == 1:
            arr = np.repeat(arr, 3)
        if arr.size != self.size:
            want = "3 floats (r, g, b)" if self.kind == "colour" else "one float"
            raise ParameterValueError(f"{where}: expected {want}, got {value!r}")
        if not np.all(np.isfinite(arr)):
            raise ParameterValueError(f"{where}: {value!r} is not finite")
        lo, hi = self.bounds
        if np.any(arr < lo) or np.any(arr > hi):
            raise ParameterValueError(f"{where}: {_fmt(arr)} is outside its bounds [{lo}, {hi}]")
        if self.kind == "colour":
            return (float(arr[0]), float(arr[1]), float(arr[2]))
        return float(arr[0])


def _fmt(arr: np.ndarray) -> str:
    return ",".join(f"{v:g}" for v in arr)


@dataclass(frozen=True)
class Model:
    """An analytic BRDF model: pure vectorized functions plus its parameter spec.

    ``rho`` computes rho(params; wi, wo) (..., 3) from checked parameters (floats and 3-arrays).
    ``basis`` gives the linear structure used by variable projection and fast colour edits:
    ``rho = sum_k basis[..., k] * x[k] + offset`` per channel, with ``x`` (K, 3) the model's
    linear unknowns (``to_linear``/``from_linear`` map colour parameters to and from ``x``).
    ``kernel`` names the model's numba formulas (``"ggx"``, ``"ashikhmin_shirley"``, ``"abc"``
    in :mod:`brdf_usd.edit._kernels` and :mod:`brdf_usd.fit._kernels`), which compute exactly
    ``rho`` and ``basis``; None (a model of your own) uses the generic numpy path.
    ``linear_rows`` are the rows ``(a, c)`` of linear inequalities ``a . x[:, ch] <= c`` (per
    channel) that keep the colours within their bounds where the box hull of x does not
    (Ashikhmin-Shirley: ``Rd <= 1`` is ``Rd (1 - Rs) + Rs <= 1``).
    """

    name: str
    parameters: tuple[Parameter, ...]
    rho: Callable[..., np.ndarray]
    basis: Callable[..., tuple[np.ndarray, np.ndarray]]
    to_linear: Callable[[Mapping[str, Value]], np.ndarray]
    from_linear: Callable[[Mapping[str, Value], np.ndarray], Params]
    doc: str = ""
    kernel: str | None = None
    linear_rows: tuple[tuple[tuple[float, ...], float], ...] = ()
    by_name: dict[str, Parameter] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "by_name", {p.name: p for p in self.parameters})

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in spec order."""
        return tuple(p.name for p in self.parameters)

    @property
    def colour_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters if p.kind == "colour")

    @property
    def scalar_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters if p.kind == "scalar")

    def parameter(self, name: str) -> Parameter:
        """The spec of one parameter; the error lists the valid names."""
        try:
            return self.by_name[name]
        except KeyError:
            raise UnknownParameterError(
                f"model {self.name!r} has no parameter {name!r}; valid parameters: "
                f"{choices(self.names)}"
            ) from None

    def defaults(self) -> Params:
        return {p.name: p.default for p in self.parameters}

    def check(
        self, params: Mapping[str, Value] | None = None, base: Mapping | None = None
    ) -> Params:
        """Complete, checked parameters: ``params`` over ``base`` over the defaults."""
        out = dict(self.defaults())
        for source in (base, params):
            for name, value in (source or {}).items():
                out[name] = self.parameter(name).check(value, self.name)
        return out

    def evaluate(self, params: Mapping[str, Value], wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """rho(params; wi, wo) in 1/sr, (..., 3); 0 where either direction is below the horizon."""
        p = self.check(params)
        wi = np.asarray(wi, np.float64)
        wo = np.asarray(wo, np.float64)
        return self.rho(_arrays(p), wi, wo)

    def linear_basis(self, params: Mapping[str, Value], wi, wo) -> tuple[np.ndarray, np.ndarray]:
        """(basis (..., K), offset (...,) or (..., 3)) at the nonlinear parameters of ``params``."""
        p = self.check(params)
        return self.basis(_arrays(p), np.asarray(wi, np.float64), np.asarray(wo, np.float64))


def _arrays(p: Mapping[str, Value]) -> dict[str, np.ndarray | float]:
    return {k: (np.asarray(v, np.float64) if isinstance(v, tuple) else v) for k, v in p.items()}


def identity_linear(names: tuple[str, ...]):
    """to_linear/from_linear for models whose linear unknowns are their colour parameters."""

    def to_linear(params: Mapping[str, Value]) -> np.ndarray:
        return np.array([np.broadcast_to(np.asarray(params[n], float), 3) for n in names])

    def from_linear(params: Mapping[str, Value], x: np.ndarray) -> Params:
        out = dict(params)
        for n, row in zip(names, np.asarray(x, float), strict=True):
            out[n] = tuple(float(v) for v in row)
        return out

    return to_linear, from_linear


def local_frame(wi: np.ndarray, wo: np.ndarray):
    """cos_i, cos_o, h, cos_h, cos_d (= wi . h) and the above-horizon mask, broadcast."""
    cos_i = wi[..., 2]
    cos_o = wo[..., 2]
    h = wi + wo
    with np.errstate(invalid="ignore", divide="ignore"):
        h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    cos_h = h[..., 2]
    cos_d = np.sum(wi * h, axis=-1)
    above = (cos_i > 0) & (cos_o > 0)
    return cos_i, cos_o, h, cos_h, cos_d, above


def finite_mask(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """True where both directions are finite; models return NaN elsewhere."""
    return np.isfinite(wi).all(axis=-1) & np.isfinite(wo).all(axis=-1)


def schlick_weight(cos_d: np.ndarray) -> np.ndarray:
    """(1 - cos_d)^5, the Schlick Fresnel blend weight."""
    m = np.clip(1.0 - cos_d, 0.0, 1.0)
    m2 = m * m
    return m2 * m2 * m


def dielectric_fresnel(cos_d: np.ndarray, ior: float) -> np.ndarray:
    """Unpolarized Fresnel reflectance of a dielectric of index ``ior`` at cosine ``cos_d``.

    F = 1/2 a^2 (1 + b^2), a = (g - c) / (g + c), b = (c (g + c) - 1) / (c (g - c) + 1),
    g = sqrt(ior^2 - 1 + c^2) (Cook and Torrance 1982); total internal reflection (g^2 < 0,
    only for ior < 1) is 1, and ior = 1 at c = 0 (0/0: no index contrast) is 0.
    """
    c = np.clip(cos_d, 0.0, 1.0)
    g2 = ior * ior - 1.0 + c * c
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.sqrt(g2)
        a = (g - c) / (g + c)
        b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
        f = 0.5 * a * a * (1.0 + b * b)
    return np.where(g2 < 0.0, 1.0, np.nan_to_num(f, nan=0.0))


INV_PI = 1.0 / math.pi
