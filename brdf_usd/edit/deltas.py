"""Edit requests and edit deltas: what an edit asks for, stored against the fit it was made on.

:func:`edit_deltas` stores an edit in each parameter's edit space (scalars ``"linear"`` as
differences, ``"log"`` as ``ln(edited / base)``; colours ``"perceptual"`` as ``(dhue_deg,
dsaturation, dlightness)``, :func:`brdf_usd.colour.hsl_offsets`); :func:`apply_deltas` applies
them to a (possibly new) base. :func:`check_blend` and :func:`auto_blend` are the large-edit
blend (:mod:`brdf_usd.edit`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import ParameterValueError, UnknownParameterError, choices
from ..models import resolve as _model
from ..models.base import Model, Params, Value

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
        from ..colour import hsl_offsets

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


#: The colour offsets of an edit request, in the order of a perceptual delta's components.
OFFSETS = ("hue", "saturation", "lightness")


def edit_request(
    model: str | Model,
    base_params: Mapping[str, Value],
    *,
    set: Mapping[str, Value] | None = None,
    hue: Mapping[str, float] | None = None,
    saturation: Mapping[str, float] | None = None,
    lightness: Mapping[str, float] | None = None,
    old_deltas: Mapping[str, Value] | None = None,
) -> dict[str, Value]:
    """The deltas of an edit request against the fit ``base_params``: the one request path of
    ``usdbrdf edit`` on a stage, :func:`brdf_usd.usd.ops.edit_stage` and the web editor.

    ``set``: absolute edited values (a number, or 3 for a colour), each replacing its
    parameter's delta (:func:`edit_deltas`; the base value itself clears it). ``hue`` (degrees),
    ``saturation`` and ``lightness``: offsets of perceptual colour parameters, each replacing
    that component of the colour's delta. Deltas of parameters not named keep their
    ``old_deltas`` values, so requests accumulate; an all-zero colour offset is no delta.

    Raises :class:`~brdf_usd.errors.UnknownParameterError` for a name the model lacks, and
    :class:`~brdf_usd.errors.ParameterValueError` naming the request key and parameter for a
    value out of bounds, an offset of a non-colour parameter or an offset that is not a finite
    number. The result is not checked against the bounds: :func:`apply_deltas` does that.
    """
    m = _model(model)
    base = m.check(base_params)
    deltas = dict(old_deltas or {})
    for name, value in (set or {}).items():
        spec = m.parameter(name)
        value = spec.check(value, m.name)
        d = edit_deltas(m, base, {**base, name: value})
        if name in d:
            deltas[name] = d[name]
        else:
            deltas.pop(name, None)
    for index, (key, items) in enumerate(zip(OFFSETS, (hue, saturation, lightness),
                                             strict=True)):
        for name, value in (items or {}).items():
            spec = m.parameter(name)
            if spec.kind != "colour" or spec.space != "perceptual":
                raise ParameterValueError(
                    f"{key} {name}: not a colour parameter of {m.name!r}; colour parameters: "
                    f"{choices(m.colour_names)}")
            current = list(deltas.get(name, (0.0, 0.0, 0.0)))
            current[index] = _offset(value, f"{key} {name}")
            deltas[name] = tuple(current)
    for name in [k for k, d in deltas.items() if isinstance(d, tuple) and not any(d)]:
        del deltas[name]  # an all-zero offset is no edit
    return deltas


def _offset(value: Any, where: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ParameterValueError(f"{where}: {value!r} is not a number")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterValueError(f"{where}: {value!r} is not finite")
    return v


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
        from ..colour import adjust, lightness_range, rgb_to_lch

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
    else:
        with np.errstate(over="ignore", invalid="ignore"):  # beyond float range: said below
            if spec.space == "log":
                v = bv * np.exp(d if spec.kind == "colour" else d[0])
            else:
                v = bv + (d if spec.kind == "colour" else d[0])
        if not np.all(np.isfinite(v)):
            raise ParameterValueError(f"{where}: base {_fmt(b)} with edit delta {_fmt(delta)} "
                                      "is beyond the range of a float")
    lo, hi = spec.bounds
    tol = _BOUND_SNAP * max(1.0, abs(lo), abs(hi))
    v = np.where(np.abs(v - lo) <= tol, lo, v)
    v = np.where(np.abs(v - hi) <= tol, hi, v)
    return v


__all__ = [
    "AUTO_BLEND_FULL",
    "AUTO_BLEND_START",
    "MAX_CHROMA_OFFSET",
    "MAX_HUE_OFFSET",
    "OFFSETS",
    "apply_deltas",
    "auto_blend",
    "check_blend",
    "edit_deltas",
    "edit_request",
]
