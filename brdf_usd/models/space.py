"""The parameter space of the models: distances and interpolation of parameter sets, each
parameter in its own space (:attr:`brdf_usd.models.base.Parameter.space`).

Distances, interpolation and neighbours live in each parameter's own space
(:attr:`brdf_usd.models.base.Parameter.space`), each normalised so parameters are comparable:

- ``"log"`` scalars: ``|ln p - ln q| / (ln hi - ln lo)`` (so ``d(0.1, 0.2) == d(0.2, 0.4)``);
- ``"linear"`` scalars: ``|p - q| / (hi - lo)``;
- ``"perceptual"`` colours: the Euclidean distance in neutral-aligned Oklab
  (:func:`brdf_usd.colour.rgb_to_lch` in Cartesian form) divided by the lightness range of the
  greys inside the parameter's bounds (black to white for ``[0, 1]``);
- other colours: per-channel as for scalars, the RMS over the channels.

The distance of two parameter sets is the root sum of squares over the parameters compared
(all the model's, or those given). Interpolation ``p1 + t (p2 - p1)`` is linear in the same
spaces (Oklab for perceptual colours, mapped back into the bounds); ``t_i = 0`` and ``t_i = 1``
give ``p1`` and ``p2`` exactly.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Mapping

import numpy as np

from ..errors import ParameterValueError
from . import resolve
from .base import Model, Parameter, Params, Value


def _lab(rgb) -> np.ndarray:
    from ..colour import rgb_to_lch

    L, C, h = np.moveaxis(rgb_to_lch(np.asarray(rgb, np.float64)), -1, 0)
    hr = np.radians(h)
    return np.stack([L, C * np.cos(hr), C * np.sin(hr)], axis=-1)


def _colour_scale(spec: Parameter) -> float:
    return _grey_lightness_span(max(0.0, float(spec.bounds[0])), float(spec.bounds[1]))


@functools.lru_cache(maxsize=64)
def _grey_lightness_span(lo: float, hi: float) -> float:
    from ..colour import lightness_range

    lo, hi = lightness_range((lo, hi))
    return hi - lo


def _log(v: np.ndarray, spec: Parameter) -> np.ndarray:
    floor = max(float(spec.bounds[0]), 1e-12)
    return np.log(np.maximum(v, floor))


def _to_space(spec: Parameter, value: Value) -> np.ndarray:
    """A parameter value as coordinates in its space, normalised to unit range."""
    v = np.atleast_1d(np.asarray(value, np.float64))
    lo, hi = (float(b) for b in spec.bounds)
    if spec.kind == "colour" and spec.space == "perceptual":
        return _lab(v) / _colour_scale(spec)
    if spec.space == "log":
        out = _log(v, spec) / (math.log(hi) - math.log(max(lo, 1e-12)))
    else:
        out = v / (hi - lo)
    return out / math.sqrt(v.size)  # colours: RMS over channels


def distance(
    model: str | Model,
    p: Mapping[str, Value],
    q: Mapping[str, Value],
    names: Iterable[str] | None = None,
) -> float:
    """Normalised distance of two parameter sets in the parameters' own spaces.

    Parameters
    ----------
    model : model name or :class:`~brdf_usd.models.base.Model`.
    p, q : parameters; missing ones take the model's defaults.
    names : parameters to compare (default: all of the model's).

    Returns
    -------
    ``sqrt(sum_i d_i^2)`` with ``d_i`` each parameter's normalised distance (module docstring).
    """
    m = resolve(model)
    pc, qc = m.check(p), m.check(q)
    names = m.names if names is None else tuple(names)
    total = 0.0
    for name in names:
        spec = m.parameter(name)
        diff = _to_space(spec, pc[name]) - _to_space(spec, qc[name])
        total += float(np.sum(diff * diff))
    return math.sqrt(total)


def check_t(model: Model, t: float | Mapping[str, float]) -> dict[str, float]:
    """``t`` (a float or a dict by parameter, ``"*"`` for the rest, else 0.5) as a checked
    dict over every parameter; :class:`ParameterValueError` outside [0, 1]."""
    def one(value, where: str) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParameterValueError(f"{where} {value!r}: expected a number in [0, 1]") from None
        if not 0.0 <= v <= 1.0:  # also rejects NaN
            raise ParameterValueError(f"{where} {value!r}: must be in [0, 1]")
        return v

    if isinstance(t, Mapping):
        out = {n: 0.5 for n in model.names}
        default = t.get("*")
        if default is not None:
            out = {n: one(default, "t") for n in model.names}
        for name, value in t.items():
            if name == "*":
                continue
            model.parameter(name)
            out[name] = one(value, f"t for {model.name} parameter {name!r}")
        return out
    v = one(t, "t")
    return {n: v for n in model.names}


def lerp_params(
    model: str | Model,
    p1: Mapping[str, Value],
    p2: Mapping[str, Value],
    t: float | Mapping[str, float],
) -> Params:
    """``p1 + t (p2 - p1)`` in each parameter's space; ``t`` a float or a dict by parameter.

    A dict may give ``"*"`` for the parameters it does not name (else 0.5). ``t_i`` outside
    [0, 1] raises :class:`ParameterValueError`. ``t_i = 0`` / ``1`` return ``p1`` / ``p2`` exactly.
    """
    m = resolve(model)
    a, b = m.check(p1), m.check(p2)
    ts = check_t(m, t)
    out: dict[str, Value] = {}
    for spec in m.parameters:
        ti, va, vb = ts[spec.name], a[spec.name], b[spec.name]
        if ti == 0.0 or va == vb:
            out[spec.name] = va
            continue
        if ti == 1.0:
            out[spec.name] = vb
            continue
        x = np.atleast_1d(np.asarray(va, np.float64))
        y = np.atleast_1d(np.asarray(vb, np.float64))
        lo, hi = (float(v) for v in spec.bounds)
        if spec.kind == "colour" and spec.space == "perceptual":
            from ..colour import lch_to_rgb

            lab = _lab(x) + ti * (_lab(y) - _lab(x))
            L, A, B = lab
            lch = np.array([L, math.hypot(A, B), math.degrees(math.atan2(B, A)) % 360.0])
            v = np.clip(lch_to_rgb(lch), lo, hi)
        elif spec.space == "log":
            lx, ly = _log(x, spec), _log(y, spec)
            v = np.clip(np.exp(lx + ti * (ly - lx)), lo, hi)
        else:
            v = np.clip(x + ti * (y - x), lo, hi)
        out[spec.name] = tuple(float(c) for c in v) if spec.kind == "colour" else float(v[0])
    return m.check(out)


# -- the embedding and its nearest-neighbour index --------------------------------------------


def embed(model: str | Model, params: Mapping[str, Value]) -> np.ndarray:
    """Coordinates of a complete parameter set in the normalised space of :func:`distance`:
    each parameter's normalised coordinates (log for log scalars, Oklab for perceptual colours)
    concatenated, so that ``|embed(p) - embed(q)| == distance(p, q)``."""
    m = resolve(model)
    pc = m.check(params)
    # every perceptual colour in one Oklab conversion (the conversion's set-up dominates)
    perceptual = [s for s in m.parameters if s.kind == "colour" and s.space == "perceptual"]
    labs = {}
    if perceptual:
        lab = _lab(np.array([np.asarray(pc[s.name], np.float64) for s in perceptual]))
        labs = {s.name: lab[i] / _colour_scale(s) for i, s in enumerate(perceptual)}
    return np.concatenate([labs[s.name] if s.name in labs else _to_space(s, pc[s.name])
                           for s in m.parameters])


def embed_many(model: str | Model, sets: Iterable[Mapping[str, Value]]) -> np.ndarray:
    """:func:`embed` of many parameter sets, (n, d): one Oklab conversion per colour
    parameter for all of them."""
    m = resolve(model)
    checked = [m.check(p) for p in sets]
    cols = []
    for spec in m.parameters:
        v = np.array([np.atleast_1d(np.asarray(p[spec.name], np.float64)) for p in checked])
        if spec.kind == "colour" and spec.space == "perceptual":
            cols.append(_lab(v) / _colour_scale(spec))
            continue
        lo, hi = (float(b) for b in spec.bounds)
        if spec.space == "log":
            out = _log(v, spec) / (math.log(hi) - math.log(max(lo, 1e-12)))
        else:
            out = v / (hi - lo)
        cols.append(out / math.sqrt(v.shape[1]))
    return np.concatenate(cols, axis=1)


def median_params(model: str | Model, sets: Iterable[Mapping[str, Value]]) -> Params:
    """The per-parameter (per-channel for colours) median of parameter sets: what a partial
    nearest query fills the parameters it does not give with, when it edits no material."""
    m = resolve(model)
    checked = [m.check(p) for p in sets]
    if not checked:
        raise ParameterValueError(f"median of no {m.name} parameter sets")
    out: dict[str, Value] = {}
    for spec in m.parameters:
        v = np.median(np.array([np.atleast_1d(p[spec.name]) for p in checked], np.float64),
                      axis=0)
        out[spec.name] = tuple(float(c) for c in v) if spec.kind == "colour" else float(v[0])
    return m.check(out)


class ParameterIndex:
    """Nearest parameter sets of one model: a :class:`scipy.spatial.cKDTree` over
    :func:`embed`, built once; every parameter of the model is compared.

    A query gives some parameters; the others are taken from ``base`` (the fit of the material
    being edited, for "an edit of material X") or else from the median of the indexed sets
    (:func:`median_params`). Distances are those of :func:`distance`.
    """

    def __init__(self, model: str | Model, items: Iterable[tuple[str, Mapping[str, Value]]]):
        from scipy.spatial import cKDTree

        self.model = resolve(model)
        pairs = [(str(n), self.model.check(p)) for n, p in items]
        self.names = [n for n, _ in pairs]
        self.params = [p for _, p in pairs]
        if not pairs:
            raise ParameterValueError(f"no {self.model.name} fits to index")
        self.points = embed_many(self.model, self.params)
        self.median = median_params(self.model, self.params)
        self._tree = cKDTree(self.points)

    def __len__(self) -> int:
        return len(self.names)

    def complete(self, params: Mapping[str, Value],
                 base: Mapping[str, Value] | None = None) -> Params:
        """``params`` with the missing parameters from ``base``, else the median."""
        given = {self.model.parameter(n).name: v for n, v in params.items()}
        return self.model.check({**(base if base is not None else self.median), **given})

    def query(self, params: Mapping[str, Value], k: int = 1,
              base: Mapping[str, Value] | None = None) -> list[tuple[str, float]]:
        """``[(name, distance), ...]``, the ``k`` nearest first (ties by name)."""
        if int(k) < 1:
            raise ParameterValueError(f"k {k!r}: must be at least 1")
        k = min(int(k), len(self.names))
        point = embed(self.model, self.complete(params, base))
        # one more than asked, so that ties at the k-th distance are broken by name
        dist, idx = self._tree.query(point, k=min(k + 1, len(self.names)))
        found = sorted(((self.names[i], float(d)) for d, i in
                        zip(np.atleast_1d(dist), np.atleast_1d(idx), strict=True)),
                       key=lambda item: (round(item[1], 12), item[0]))
        return found[:k]
