"""The editor's request states: what a request may ask, checked, and resolved into the edited
parameters exactly as ``usdbrdf edit STAGE`` resolves its flags (:func:`parse_state`), and the
stored edit of a material as a state (:func:`stored_state`).

A *state* is what ``usdbrdf edit`` takes: ``{"prim", "model", "set": {scalar: value,
colour: [r, g, b]}, "hue": {colour: degrees}, "saturation": {colour: chroma offset},
"lightness": {colour: offset}, "blend": number | "auto", "transfer": "auto" | "ratio" |
"additive", "size": pixels, "library": bool, "t": {parameter: t}}``: ``set`` values are
absolute, ``hue``/``saturation``/``lightness`` offsets against the fit (the stored colour deltas);
what it does not name keeps the stored edit's value, as on the command line. ``library`` (only
when the editor was given a library): the edit is made through it, as ``usdbrdf edit STAGE
--library``: the check answers the choice Save stores (:func:`brdf_usd.usd.large_edit.choose`).
``t`` (an interpolated material only, :mod:`brdf_usd.usd.interpolate`): the edited parameters
are the interpolation of its sources at the per-parameter ``t`` (0 = A, 1 = B; ``set`` and the
offsets are then ignored), and Save re-authors the interpolation
(:func:`~brdf_usd.usd.interpolate.reinterpolate_stage`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ..edit.deltas import OFFSETS
from ..edit.transfer import DEFAULT_TRANSFER, check_transfer
from ..errors import (
    BrdfUsdError,
    ParameterValueError,
    UnknownParameterError,
    choices,
)

#: Preview size in pixels, and the sizes a request may ask for.
DEFAULT_SIZE = 192
SIZE_RANGE = (32, 512)
#: The deepest JSON nesting a request body may have.
MAX_DEPTH = 16
#: Keys a request state may have.
STATE_KEYS = ("prim", "model", "set", "hue", "saturation", "lightness", "blend", "transfer",
              "size", "library", "t")


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterValueError(f"{where}: {str(value)[:40]!r} is not a number")
    try:
        v = float(value)
    except OverflowError:  # a JSON integer beyond float range
        raise ParameterValueError(f"{where}: an integer of {len(str(abs(value)))} digits is "
                                  "beyond the range of a number") from None
    if not math.isfinite(v):
        raise ParameterValueError(f"{where}: {value!r} is not finite")
    return v


def _mapping(value: Any, key: str) -> Mapping:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ParameterValueError(f"{key!r} must be an object of parameter names to values, "
                                  f"got {value!r}")
    return value


def _pop_flag(body: Any, key: str, default: bool) -> tuple[Any, bool]:
    """``body`` without ``key`` and that key's boolean value (``default`` when absent)."""
    if not isinstance(body, Mapping) or key not in body:
        return body, default
    value = body[key]
    if not isinstance(value, bool):
        raise ParameterValueError(f"{key!r} must be true or false, got {value!r}")
    return {k: v for k, v in body.items() if k != key}, value


def _pop_number(body: Any, key: str, default: float, bounds: tuple[float, float]
                ) -> tuple[Any, float]:
    """``body`` without ``key`` and that key's number, checked against ``bounds``."""
    if not isinstance(body, Mapping) or key not in body:
        return body, default
    value = _number(body[key], key)
    if not bounds[0] <= value <= bounds[1]:
        raise ParameterValueError(f"{key!r} {value!r} must be in [{bounds[0]:g}, {bounds[1]:g}]")
    return {k: v for k, v in body.items() if k != key}, value


class Request:
    """A checked state: the material, its base fit, the deltas and edited parameters."""

    def __init__(self, material, sha256, base, model, deltas, edited, blend, size, transfer,
                 library=False, t=None, weights=None, sources=None):
        self.library = library  # made through the session's library
        self.t = t  # per-parameter t of an interpolated material, else None
        self.weights = weights  # (w_A, w_B) of that interpolation
        self.sources = sources  # (A, B)
        self.material = material
        self.sha256 = sha256
        self.base = base
        self.model = model
        self.deltas = deltas
        self.edited = edited
        self.blend = blend
        self.size = size
        self.transfer = transfer


def parse_state(body: Any, find_material, has_library: bool, default_size: int) -> Request:
    """Check a state and resolve its edited parameters as ``ops.edit_stage`` does.

    ``find_material(prim)``: the stage's measured material of that prim (its error names the
    valid ones); ``has_library``: the editor was given a library; ``default_size``: the
    preview size of a state that gives none.
    """
    from ..edit import apply_deltas, check_blend, edit_request
    from ..models import MODELS
    from ..usd import author as A
    from ..usd import ops

    if not isinstance(body, Mapping):
        raise ParameterValueError(f"the request must be a JSON object with keys "
                                  f"{choices(STATE_KEYS)}, got {type(body).__name__}")
    unknown = [k for k in body if k not in STATE_KEYS]
    if unknown:
        raise ParameterValueError(
            f"unknown request key {unknown[0]!r}; valid keys: {choices(STATE_KEYS)}")
    mat = find_material(body.get("prim"))
    sha = mat.sha256()
    model = body.get("model")
    if model is not None:
        if not isinstance(model, str):
            raise ParameterValueError(f"'model' must be a model name, got {model!r}")
        A.check_models([model], mat.path)
    old = A.read_edit(mat.prim)
    base = ops.current_fit(mat, model or (old.model if old else None), sha)
    m = MODELS[base.model]
    sets = {}
    for name, value in _mapping(body.get("set"), "set").items():
        m.parameter(name)
        where = f"set {name}"
        if isinstance(value, (list, tuple)):
            sets[name] = [_number(v, where) for v in value]
        else:
            sets[name] = _number(value, where)
    offsets = {key: _mapping(body.get(key), key) for key in OFFSETS}
    deltas = edit_request(
        m, base.params, set=sets, **offsets,
        old_deltas=old.deltas if old is not None and old.model == base.model else None)
    if "blend" in body:
        blend = check_blend(body["blend"])
    else:
        blend = old.blend_value if old is not None and old.model == base.model else 0.0
    if "transfer" in body:
        transfer = check_transfer(body["transfer"])
    else:
        transfer = old.transfer if old is not None else DEFAULT_TRANSFER
    library = body.get("library", False)
    if not isinstance(library, bool):
        raise ParameterValueError(f"'library' must be true or false, got {library!r}")
    if library and not has_library:
        raise ParameterValueError("'library': this editor has no library; start it with "
                                  "`usdbrdf edit STAGE --library LIBRARY.usda`")
    interp = interpolation(mat, m, body.get("t"), library)
    size = body.get("size", default_size)
    if (isinstance(size, bool) or not isinstance(size, int)
            or not SIZE_RANGE[0] <= size <= SIZE_RANGE[1]):
        raise ParameterValueError(
            f"'size' {size!r} must be a whole number of pixels in [{SIZE_RANGE[0]}, "
            f"{SIZE_RANGE[1]}]")
    if interp is not None:  # the interpolation's parameters, as re-authoring stores them
        ts, p_i, weights, sources = interp
        deltas = edit_request(m, base.params, set=p_i)
    try:
        edited = m.check(apply_deltas(m, base.params, deltas))
    except UnknownParameterError:
        raise
    except BrdfUsdError as exc:
        raise ParameterValueError(f"{mat.path}: {exc}") from None
    if interp is not None:
        return Request(mat, sha, base, m, deltas, edited, blend, size, transfer,
                       t=ts, weights=weights, sources=sources)
    return Request(mat, sha, base, m, deltas, edited, blend, size, transfer, library=library)


def interpolation(mat, m, t: Any, library: bool):
    """(t, p_I, (w_A, w_B), (A, B)) of a state's ``t`` on an interpolated material (None
    without ``t``)."""
    from ..edit.interpolate import interpolation_weights
    from ..models.space import check_t
    from ..usd import interpolate as I
    from ..usd.ops import current_fit
    from ..usd.stage import get_material

    sources = I.source_paths(mat)
    if t is None:
        return None
    if sources is None:
        raise ParameterValueError(f"'t': {mat.path} is not an interpolated material (make "
                                  "one with `usdbrdf interpolate STAGE`)")
    if library:
        raise ParameterValueError(f"{mat.path}: an interpolated material cannot be edited "
                                  "through a library")
    if not isinstance(t, Mapping):
        raise ParameterValueError(f"'t' must be an object of parameter names to t in "
                                  f"[0, 1], got {t!r}")
    for name, v in t.items():
        _number(v, f"t {name}")
    ts = check_t(m, dict(t))
    fa, fb = (current_fit(get_material(mat.prim.GetStage(), p), m.name) for p in sources)
    p_i, w1, w2 = interpolation_weights(m, fa.params, fb.params, ts)
    return ts, p_i, (w1, w2), sources


def stored_state(mat, base, edit) -> tuple[dict, str | None]:
    """The stored edit as a state (the fit itself when there is none for this model)."""
    from ..edit import apply_deltas
    from ..models import MODELS

    m = MODELS[base.model]
    same = edit is not None and edit.model == base.model
    deltas = dict(edit.deltas) if same else {}
    state: dict = {"prim": mat.path, "model": base.model, "set": {},
                   **{k: {} for k in OFFSETS},
                   "blend": edit.blend_value if same else 0.0,
                   "transfer": edit.transfer if edit is not None else DEFAULT_TRANSFER}
    problem = None
    for p in m.parameters:
        if p.kind == "colour" and p.space == "perceptual":
            d = deltas.get(p.name, (0.0, 0.0, 0.0))
            for key, v in zip(OFFSETS, d, strict=True):
                state[key][p.name] = float(v)
            continue
        try:
            value = apply_deltas(m, base.params, {p.name: deltas[p.name]})[p.name] \
                if p.name in deltas else base.params[p.name]
        except BrdfUsdError as exc:
            problem = f"{mat.path}: the stored edit is out of bounds on this fit ({exc})"
            value = base.params[p.name]
        state["set"][p.name] = list(value) if isinstance(value, tuple) else value
    return state, problem


# -- the JSON of a request body ----------------------------------------------------------


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def _huge_number(data: Any) -> str | None:
    """The field (``set.roughness``, ``hue.specular``, ``blend``) of the first JSON integer of a
    parsed body too large for a float (checked before any field converts it), else None."""
    stack = [(data, "")]
    while stack:
        value, where = stack.pop()
        if isinstance(value, dict):
            stack.extend((v, f"{where}.{k}" if where else str(k)) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, f"{where}[{i}]") for i, v in enumerate(value))
        elif isinstance(value, int) and not isinstance(value, bool):
            try:
                float(value)
            except OverflowError:
                return where or "the body"
    return None


def _depth(data: Any) -> int:
    """How deeply a parsed JSON value nests (a scalar: 0), without recursion."""
    deepest, stack = 0, [(data, 0)]
    while stack:
        value, level = stack.pop()
        if isinstance(value, (dict, list)):
            level += 1
            deepest = max(deepest, level)
            if deepest > MAX_DEPTH:
                break
            stack.extend((v, level) for v in (value.values() if isinstance(value, dict)
                                              else value))
    return deepest
