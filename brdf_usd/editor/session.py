"""The editor's domain: a stage's measured materials, request states, previews and saves.

Everything goes through the pieces the CLI uses: discovery and fits from :mod:`brdf_usd.usd`,
edits as deltas (:func:`brdf_usd.edit.edit_request` / :func:`~brdf_usd.edit.apply_deltas`), the
share of the residual the transfer changes from :class:`brdf_usd.edit.EditSession`, GLSL previews
(:mod:`brdf_usd.render`, in a child process, see :mod:`.render_worker`), the verdict of
:func:`brdf_usd.physics.verdict` of the table publish writes (:meth:`EditorSession.table`, through
:func:`brdf_usd.usd.ops.edited_table`; with the incident-plane BRDF slice, in a request of its
own: :meth:`EditorSession.check`), Save is :func:`brdf_usd.usd.ops.edit_stage` itself, so a save
equals ``usdbrdf edit STAGE --material PRIM --set ... --hue ...`` and lands in the stage's edits
layer (never the asset's own layers), and Publish is :func:`brdf_usd.usd.publish.publish` (in a
child process, see :mod:`.publish_worker`). The transport is :mod:`.http`.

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

import base64
import contextlib
import json
import math
import time
from collections.abc import Mapping
from typing import Any

from ..edit.deltas import OFFSETS
from ..edit.transfer import DEFAULT_TRANSFER, check_transfer
from ..errors import (
    BrdfUsdError,
    ParameterValueError,
    RenderError,
    UnknownParameterError,
    choices,
)

#: Preview size in pixels, and the sizes a request may ask for.
DEFAULT_SIZE = 192
SIZE_RANGE = (32, 512)
#: Keys a request state may have.
STATE_KEYS = ("prim", "model", "set", "hue", "saturation", "lightness", "blend", "transfer",
              "size", "library", "t")
#: Largest chroma offset a saturation slider reaches (OkLCh chroma of sRGB is below ~0.33).
MAX_CHROMA = 0.4
#: The residual views of a preview: the edited table against the edited fit (what the edit
#: keeps of the measurement's own detail), or the edit's own, the edited fit against the fit
#: (``usdbrdf preview --residual edit``).
RESIDUALS = ("table", "edit")
#: The BRDF slice of ``POST /api/check``: the incident plane at this incident angle (degrees),
#: outgoing angles signed (negative: the side of the mirror direction) in 1 degree steps.
SLICE_THETA_I = 45.0
SLICE_THETA_O = tuple(float(t) for t in range(-89, 90))


def incident_plane(theta_i: float, theta_o) -> tuple:
    """(wi (3,), wo (n, 3)) of the incident-plane slice: wi at ``theta_i`` degrees in the x-z
    plane, wo at each signed ``theta_o`` degrees in the same plane (the mirror direction is
    ``theta_o = -theta_i``)."""
    import numpy as np

    ti = math.radians(float(theta_i))
    to = np.radians(np.asarray(theta_o, np.float64))
    wi = np.array([math.sin(ti), 0.0, math.cos(ti)])
    wo = np.stack([np.sin(to), np.zeros_like(to), np.cos(to)], axis=-1)
    return wi, wo


def srgb_hex(rgb) -> str:
    """A linear Rec.709 colour as a display ``#rrggbb``: the previews' display path
    (:func:`brdf_usd.render.images.to_display`, OCIO), clipped to [0, 1]."""
    import numpy as np

    from ..render.images import to_display

    v = np.nan_to_num(np.clip(np.asarray(rgb, np.float64).ravel()[:3], 0.0, 1.0))
    return "#" + "".join(f"{int(c):02x}" for c in to_display(v.reshape(1, 1, 3))[0, 0])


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


class _Request:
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


class EditorSession:
    """The work behind the API, on one stage (call it from one thread at a time).

    Parameters
    ----------
    stage_path : the stage (its measured materials need fits: ``usdbrdf fit STAGE``).
    size : default preview size in pixels.
    library : a library (``usdbrdf db build``) edits may be made through (the state's
        ``"library"``); not a library: a :class:`~brdf_usd.errors.DatabaseError` here.
    """

    def __init__(self, stage_path: str, size: int = DEFAULT_SIZE, library: str | None = None):
        from pathlib import Path

        from ..usd.stage import open_stage, select_materials

        self.stage_path = str(stage_path)
        self.size = int(size)
        self.library = self.library_path = None
        if library is not None:
            from ..usd.library import Library

            self.library = Library.open(library)  # a DatabaseError names the problem
            self.library_path = str(Path(library).resolve())
        select_materials(open_stage(self.stage_path), None)  # a StageError names the problem
        from .render_worker import RenderProcess

        self.renderer = RenderProcess(self.size)
        self._measured: dict[tuple[str, str], object] = {}
        self._editor: tuple[tuple, object] | None = None
        self._originals: dict[tuple, str] = {}
        self._held = None
        self._source_rec: tuple[tuple, float] | None = None  # (file, sha) -> reciprocity

    def close(self) -> None:
        self.renderer.close()

    def warm(self, prim: str | None = None) -> None:
        """Do the first-use work (imports, the table, the editor's caches) of one material's
        stored state ahead of the page's first preview; failures wait for the real request."""
        with contextlib.suppress(BrdfUsdError):
            from ..usd.stage import find_materials

            prim = prim or next(
                (m.path for m in find_materials(self._stage()) if m.asset), None)
            if prim is None:
                return
            stored = self.material(prim)["stored"]
            req = self.request(stored)
            self._editor_for(req).clamped_fraction(req.edited)
            from ..colour import rgb_to_lch
            from ..physics import THETA_I, hemisphere_quadrature

            rgb_to_lch((0.5, 0.5, 0.5))
            hemisphere_quadrature(THETA_I)
            editor = self._editor_for(req)
            from ..physics import reciprocity_error, verdict

            key = (str(req.material.require_file()), req.sha256)
            self._source_rec = (key, reciprocity_error(editor.measured))
            # the verdict's passes on the source's grid (a re-placed or blended table, which
            # the check judges, can take seconds: it waits for the check)
            verdict(editor.apply(req.edited), source_reciprocity=self._source_rec[1])

    # -- reading ---------------------------------------------------------------------------

    def _stage(self, fresh: bool = True):
        """The stage, held (the prims handed out expire with it); ``fresh``: reopened, so that
        other processes' saves are picked up (previews reuse the last one: a slider move does
        not recompose the stage)."""
        from ..usd.stage import open_stage

        if fresh or self._held is None:
            self._held = open_stage(self.stage_path)
        return self._held

    def _material(self, prim: Any, fresh: bool = True):
        from ..usd.stage import find_materials, get_material

        stage = self._stage(fresh)
        if not prim or not isinstance(prim, str):
            raise ParameterValueError(
                f"give 'prim', one of the measured materials of {self.stage_path}: "
                f"{choices(m.path for m in find_materials(stage))}")
        return get_material(stage, prim)

    def materials(self) -> dict:
        """``GET /api/materials``."""
        from ..usd import author as A
        from ..usd.stage import find_materials

        stage = self._stage()
        layer = A.find_edits_layer(stage)
        out = []
        for m in find_materials(stage):
            item: dict = {"path": m.path, "name": m.name, "file": m.asset, "format": m.format,
                          "models": [], "stale_models": [], "edited": False, "edit_model": None,
                          "problem": None}
            try:
                sha = m.sha256()
            except BrdfUsdError as exc:
                item["problem"] = str(exc)
                out.append(item)
                continue
            fits = A.read_fits(m.prim)
            item["models"] = [k for k, f in fits.items() if f.sha256 == sha]
            item["stale_models"] = [k for k, f in fits.items() if f.sha256 != sha]
            edit = A.read_edit(m.prim)
            if edit is not None:
                item["edited"], item["edit_model"] = True, edit.model
            if not item["models"]:
                item["problem"] = (f"{m.path}: no fit matches its measured file; run "
                                   f"`usdbrdf fit {self.stage_path}`")
            out.append(item)
        return {"stage": self.stage_path,
                "edits_layer": layer.realPath if layer is not None else None,
                "materials": out}

    def material(self, prim: Any, model: str | None = None) -> dict:
        """``GET /api/material``."""
        from ..colour import lightness_range, rgb_to_lch
        from ..models import MODELS
        from ..usd import author as A
        from ..usd import ops

        mat = self._material(prim)
        sha = mat.sha256()
        if model is not None:
            A.check_models([model], mat.path)
        base = ops.current_fit(mat, model or None, sha)
        m = MODELS[base.model]
        fits = A.read_fits(mat.prim)
        edit = A.read_edit(mat.prim)
        stored, problem = self._stored_state(mat, base, edit)
        choice, interpolation = self._stored_choice(mat, base.model, edit, stored)
        params = []
        for p in m.parameters:
            item = {"name": p.name, "kind": p.kind, "space": p.space,
                    "bounds": list(p.bounds), "default": p.default, "doc": p.doc,
                    "fit": base.params[p.name]}
            if p.kind == "colour" and p.space == "perceptual":
                L, C, _ = (float(v) for v in rgb_to_lch(base.params[p.name]))
                lo_l, hi_l = lightness_range((max(0.0, p.bounds[0]), p.bounds[1]))
                hi_l = min(hi_l, max(1.0, 2.0 * L))
                ranges = {"hue": [-180.0, 180.0],
                          "saturation": [-C, max(MAX_CHROMA, 2.0 * C) - C],
                          "lightness": [lo_l - L, hi_l - L]}
                for key in OFFSETS:
                    v = stored[key].get(p.name, 0.0)
                    ranges[key] = [min(ranges[key][0], v), max(ranges[key][1], v)]
                item.update(control="hsl", ranges=ranges, fit_hex=srgb_hex(base.params[p.name]))
            elif p.kind == "colour":
                item.update(control="rgb", fit_hex=srgb_hex(base.params[p.name]))
            else:
                item.update(control="log" if p.space == "log" else "linear")
            params.append(item)
        return {
            "path": mat.path, "name": mat.name, "file": mat.asset, "format": mat.format,
            "sha256": sha, "model": base.model,
            "models": [k for k, f in fits.items() if f.sha256 == sha],
            "fit": {"model": base.model, "metric": base.metric, "error": base.error,
                    "params": base.params},
            "parameters": params, "stored": stored, "has_edit": edit is not None,
            "edit_model": edit.model if edit is not None else None, "problem": problem,
            "library": self.library_path, "choice": choice, "interpolation": interpolation,
        }

    def _stored_choice(self, mat, model: str, edit, stored: dict) -> tuple[dict | None,
                                                                          dict | None]:
        """The stored edit's choice (:func:`brdf_usd.usd.ops.edit_choice`) as the page shows
        it, and the interpolation of an interpolated material; sets ``stored["library"]`` /
        ``stored["t"]`` (the toggle starts on when the stored edit went through a library)."""
        from ..usd import interpolate as I
        from ..usd import ops
        from ..usd.large_edit import LibraryChoice

        interpolation = None
        sources = I.source_paths(mat)
        if sources is not None:
            try:
                ts = I.stored_t(mat, model)
                choice = ops.edit_choice(mat, model)
            except BrdfUsdError as exc:  # a source gone or re-measured: no t sliders
                return None, {"sources": list(sources), "t": None, "weights": None,
                              "problem": str(exc)}
            stored["t"] = ts
            interpolation = {"sources": list(sources), "t": ts,
                             "weights": list(choice.weights), "problem": None}
            return None, interpolation
        try:
            choice = ops.edit_choice(mat, model) if edit is not None else None
        except BrdfUsdError as exc:
            return {"kind": "library", "problem": str(exc)}, None
        if self.library is not None:
            stored["library"] = isinstance(choice, LibraryChoice)
        if not isinstance(choice, LibraryChoice):
            return None, None
        return {"kind": "library", "problem": None, **_choice_view(choice)}, None

    def _stored_state(self, mat, base, edit) -> tuple[dict, str | None]:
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

    # -- a state ---------------------------------------------------------------------------

    def request(self, body: Any, fresh: bool = True) -> _Request:
        """Check a state and resolve its edited parameters as ``ops.edit_stage`` does."""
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
        mat = self._material(body.get("prim"), fresh)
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
        if library and self.library is None:
            raise ParameterValueError("'library': this editor has no library; start it with "
                                      "`usdbrdf edit STAGE --library LIBRARY.usda`")
        interp = self._interpolation(mat, m, body.get("t"), library)
        size = body.get("size", self.size)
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
            return _Request(mat, sha, base, m, deltas, edited, blend, size, transfer,
                            t=ts, weights=weights, sources=sources)
        return _Request(mat, sha, base, m, deltas, edited, blend, size, transfer,
                        library=library)

    def _interpolation(self, mat, m, t: Any, library: bool):
        """(t, p_I, (w_A, w_B), (A, B)) of a state's ``t`` on an interpolated material (None
        without ``t``)."""
        from ..library.interpolate import interpolation_weights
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

    def applies_to(self, req: _Request, choice=None) -> dict | None:
        """What publish applies the edit to, beside the previews' own measurement: the
        interpolation's sources with their weights, the library choice of a state made
        through the library (``{"choice": None}``: the original is nearest), else None.
        ``choice``: the state's :meth:`choice`, when already made."""
        if req.t is not None:
            return {"kind": "interpolation", "original_weight": req.weights[0],
                    "materials": [{"name": req.sources[1], "weight": req.weights[1]}],
                    "sources": list(req.sources), "weights": list(req.weights)}
        if not req.library:
            return None
        choice = self.choice(req) if choice is None else choice
        if choice is None:
            return {"kind": "library", "library": self.library_path, "choice": None,
                    "original_weight": 1.0, "materials": []}
        return {"kind": "library", "choice": choice.to_dict(), **_choice_view(choice)}

    def choice(self, req: _Request):
        """What else publish applies the state's edit to (the ``library`` of
        :func:`brdf_usd.usd.ops.edited_table`): the interpolation's other source at the
        state's weights, the library choice Save stores (:func:`brdf_usd.usd.large_edit.
        choose`), or None (reads the stage: call it on the work thread)."""
        if req.t is not None:
            from ..usd.interpolate import SourceChoice, StageSource
            from ..usd.ops import current_fit
            from ..usd.stage import get_material

            b = get_material(req.material.prim.GetStage(), req.sources[1])
            fb = current_fit(b, req.model.name)
            return SourceChoice(StageSource(b.path, b.require_file(), fb.sha256,
                                            dict(fb.params), fb.error, fb.metric),
                                (float(req.weights[0]), float(req.weights[1])))
        if not req.library:
            return None
        from ..usd.large_edit import choose

        return choose(self.library, req.model.name, req.edited, req.base.params,
                      req.material.format, req.sha256)

    def table(self, req: _Request, editor, choice=None):
        """The edited table publish writes for the state (:func:`brdf_usd.usd.ops.
        edited_table`: an RGL lobe edit re-placed, the library choice or the interpolation
        blended in), with the material's :class:`~brdf_usd.edit.EditSession` ``editor``
        reused; ``choice``: the state's :meth:`choice`."""
        from ..usd.ops import edited_table

        fit_error = req.base.error if req.base.metric == "log" else None
        return edited_table(editor.measured, req.model.name, req.base.params, fit_error,
                            req.edited, req.blend, req.transfer, choice, session=editor)

    def _editor_for(self, req: _Request):
        """The :class:`~brdf_usd.edit.EditSession` of the material and fit (the latest one kept)."""
        from ..edit import EditSession
        from ..measured import load

        file = str(req.material.require_file())
        key = (file, req.sha256, req.model.name, json.dumps(req.base.params, sort_keys=True),
               req.transfer)
        if self._editor is not None and self._editor[0] == key:
            return self._editor[1]
        measured = self._measured.get((file, req.sha256))
        if measured is None:
            self._measured.clear()
            measured = self._measured[(file, req.sha256)] = load(file)
        self._editor = None  # let the old caches go before building the new ones
        fit_error = req.base.error if req.base.metric == "log" else None
        editor = EditSession(measured, req.model, req.base.params, prepare=False,
                             transfer=req.transfer, fit_error=fit_error)
        self._editor = (key, editor)
        return editor

    def _verdict(self, req: _Request, editor, choice=None):
        """The plausibility verdict (:func:`brdf_usd.physics.verdict`) of the table publish
        writes (:meth:`table`), as ``usdbrdf edit``, validate and the publish gate judge it
        (the source's reciprocity error measured once per table)."""
        from ..physics import reciprocity_error, verdict

        key = (str(req.material.require_file()), req.sha256)
        if self._source_rec is None or self._source_rec[0] != key:
            self._source_rec = (key, reciprocity_error(editor.measured))
        return verdict(self.table(req, editor, choice), source_reciprocity=self._source_rec[1])

    def preview(self, body: Any) -> dict:
        """``POST /api/preview``: the images, and with ``"verdict": true`` (the default) the
        plausibility verdict and the share of the residual the transfer changes. ``"residual"``
        picks the residual image, one of :data:`RESIDUALS` (default ``"table"``).

        The page asks for those apart (``"verdict": false``, then :meth:`check` once the
        sliders rest), so that a slider move waits for the images only: the share (a pass over
        the whole table) is then computed only when the blend is ``"auto"`` (it sets the
        blend), and the model's albedo while the render child draws.
        """
        from ..edit import auto_blend
        from ..physics import plausibility
        from ..render.shading import Shading

        t0 = time.perf_counter()
        body, with_verdict = _pop_flag(body, "verdict", True)
        residual = "table"
        if isinstance(body, Mapping) and "residual" in body:
            residual = body["residual"]
            if residual not in RESIDUALS:
                raise ParameterValueError(f"'residual' {residual!r}: unknown; valid residuals: "
                                          f"{choices(RESIDUALS)}")
            body = {k: v for k, v in body.items() if k != "residual"}
        req = self.request(body, fresh=False)
        editor = self._editor_for(req)
        choice = self.choice(req) if with_verdict or req.library else None
        fraction = None
        if with_verdict or req.blend == "auto":
            fraction = editor.clamped_fraction(req.edited)
        blend = auto_blend(fraction) if req.blend == "auto" else float(req.blend)
        name = req.model.name
        shading = Shading.for_editor(editor, req.edited, blend)
        file = str(req.material.require_file())
        images: dict[str, str | None] = {"edited": None, "analytic": None, "measured": None,
                                         "residual": None}
        residual_max = None
        render_error = None
        original_key = (file, req.sha256, req.size)
        how = (shading.transfer, list(shading.eps_rho), shading.tau,
               None if shading.energy is None else [list(r) for r in shading.energy])
        shadings = [("edited", name, req.base.params, req.edited, blend, *how),
                    ("analytic", name, req.edited, None, 0.0, *how)]
        if original_key not in self._originals:
            shadings.append(("measured", name, None, None, 0.0, *how))
        pair, no_png = (0, 1), []
        if residual == "edit":  # the fit drawn for the residual only
            pair, no_png = (1, len(shadings)), [len(shadings)]
            shadings.append(("analytic", name, req.base.params, None, 0.0, *how))
        meanwhile: dict = {}

        def while_rendering() -> None:  # the parent's own work, beside the child's
            meanwhile["ran"] = True
            if with_verdict:
                meanwhile["model"] = plausibility(name, req.edited, reciprocity=False)
                meanwhile["edited"] = self._verdict(req, editor, choice)

        try:
            reply = self.renderer.render_reply({
                "file": file, "sha256": req.sha256, "size": req.size, "exposure": 0.0,
                "shadings": shadings, "residual": pair, "no_png": no_png},
                while_rendering=while_rendering)
        except RenderError as exc:
            render_error = str(exc)
            if "ran" not in meanwhile:
                while_rendering()
        else:
            pngs = reply["png"]
            urls = ["data:image/png;base64," + base64.b64encode(p).decode("ascii")
                    for p in pngs]
            residual_max = reply.get("residual_max")
            images["residual"] = urls.pop()
            images["edited"], images["analytic"] = urls[0], urls[1]
            if len(urls) > 2:
                if len(self._originals) > 8:
                    self._originals.clear()
                self._originals[original_key] = urls[2]
            images["measured"] = self._originals.get(original_key)
        swatches = {p.name: {"fit": srgb_hex(req.base.params[p.name]),
                             "edited": srgb_hex(req.edited[p.name])}
                    for p in req.model.parameters if p.kind == "colour"}
        verdict = None
        if with_verdict:
            verdict = {"edited": meanwhile["edited"].to_dict(),
                       "model": meanwhile["model"].to_dict(), "ok": meanwhile["edited"].ok}
        return {
            "prim": req.material.path, "model": name, "images": images,
            "residual": residual, "residual_max": residual_max,
            "render_error": render_error, "edited": req.edited, "deltas": req.deltas,
            "fit": req.base.params, "swatches": swatches, "clamped_fraction": fraction,
            "blend": blend, "blend_mode": "auto" if req.blend == "auto" else "fixed",
            "transfer": req.transfer, "eps": list(shading.eps_rho), "tau": shading.tau,
            "plausibility": verdict, "size": req.size,
            "applies_to": self.applies_to(req, choice),
            "seconds": time.perf_counter() - t0,
        }

    def check(self, body: Any, cancelled=None) -> dict:
        """``POST /api/check``: the plausibility verdict of the edited table publish writes
        (:meth:`table`: an RGL lobe edit's re-placed grid, the library choice, the
        interpolation's weights; exactly as ``usdbrdf edit`` prints it) and the
        incident-plane BRDF slice of the measurement, the fit, the edited fit and that table.

        :meth:`prepare_check` then :meth:`run_check` (the server runs the second off the work
        thread, so that previews do not wait for it)."""
        return self.run_check(self.prepare_check(body), cancelled)

    def prepare_check(self, body: Any) -> tuple:
        """The checked state of a check and its :class:`~brdf_usd.edit.EditSession` (the part
        that reads the stage and the session's caches)."""
        from ..physics import reciprocity_error

        body, _ = _pop_flag(body, "verdict", True)
        body, theta_i = _pop_number(body, "theta_i", SLICE_THETA_I, (0.0, 89.0))
        req = self.request(body, fresh=False)
        editor = self._editor_for(req)
        key = (str(req.material.require_file()), req.sha256)
        if self._source_rec is None or self._source_rec[0] != key:
            self._source_rec = (key, reciprocity_error(editor.measured))
        choice = self.choice(req)
        return (req, editor, theta_i, self._source_rec[1], self.applies_to(req, choice),
                choice)

    def run_check(self, prepared: tuple, cancelled=None) -> dict:
        """The numbers of a prepared check (no stage access); ``cancelled()``, if given, is
        asked between its steps: when true, the answer is ``{"superseded": True}``."""
        import numpy as np

        from ..edit import auto_blend
        from ..physics import plausibility, verdict
        from ..render.shading import Shading

        t0 = time.perf_counter()
        req, editor, theta_i, source_reciprocity, applies, choice = prepared
        stop = cancelled or (lambda: False)
        fraction = editor.clamped_fraction(req.edited)
        blend = auto_blend(fraction) if req.blend == "auto" else float(req.blend)
        name = req.model.name
        if stop():
            return {"superseded": True}
        table = self.table(req, editor, choice)  # what publish writes
        if stop():
            return {"superseded": True}
        report = verdict(table, source_reciprocity=source_reciprocity)
        if stop():
            return {"superseded": True}
        model_report = plausibility(name, req.edited, reciprocity=False)
        wi, wo = incident_plane(theta_i, SLICE_THETA_O)
        curves = {
            "measured": editor.measured.evaluate(wi, wo),
            "fit": Shading("analytic", name, req.base.params).evaluate(wi, wo),
            "edited_fit": Shading("analytic", name, req.edited).evaluate(wi, wo),
            "edited": table.evaluate(wi, wo),
        }
        return {
            "prim": req.material.path, "model": name, "blend": blend,
            "blend_mode": "auto" if req.blend == "auto" else "fixed",
            "clamped_fraction": fraction,
            "plausibility": {"edited": report.to_dict(), "model": model_report.to_dict(),
                             "ok": report.ok},
            "slice": {"theta_i": theta_i, "theta_o": list(SLICE_THETA_O), "unit": "1/sr",
                      **{k: np.nan_to_num(v, nan=0.0).tolist() for k, v in curves.items()}},
            "applies_to": applies, "edited": req.edited,
            "seconds": time.perf_counter() - t0,
        }

    def publish(self) -> dict:
        """``POST /api/publish``: :func:`brdf_usd.usd.publish.publish` on the stage, in a child
        process (:mod:`.publish_worker`); its report, or the message that stopped it (a
        material whose edit fails the gate), and the seconds it took."""
        from .publish_worker import publish_in_child

        t0 = time.perf_counter()
        reply = publish_in_child(self.stage_path)
        return {**reply, "seconds": time.perf_counter() - t0}

    def save(self, body: Any) -> dict:
        """``POST /api/save``: the whole state through :func:`brdf_usd.usd.ops.edit_stage`."""
        from ..usd import author as A
        from ..usd import ops

        req = self.request(body)  # every check before anything is written
        m = req.model
        if req.t is not None:
            from ..usd.interpolate import reinterpolate_stage

            rec = reinterpolate_stage(self.stage_path, req.material.path, req.t, m.name,
                                      req.blend, req.transfer)
            layer = A.find_edits_layer(self._stage())
            after = self.material(req.material.path, m.name)
            return {"saved": True, "material": rec.material, "model": rec.model,
                    "edited": rec.params, "weights": list(rec.weights), "t": req.t,
                    "blend": req.blend, "transfer": req.transfer,
                    "edits_layer": layer.realPath if layer is not None else None,
                    "stored": after["stored"], "choice": after["choice"],
                    "interpolation": after["interpolation"]}
        sets, offsets = {}, {k: {} for k in OFFSETS}
        for p in m.parameters:
            if p.kind == "colour" and p.space == "perceptual" and p.name in req.deltas:
                for key, v in zip(OFFSETS, req.deltas[p.name], strict=True):
                    offsets[key][p.name] = v
            else:  # the edited value (the fit's own value clears a stored delta)
                sets[p.name] = req.edited[p.name]
        record = ops.edit_stage(self.stage_path, req.material.path, m.name, sets,
                                offsets["hue"], offsets["saturation"], offsets["lightness"],
                                req.blend, req.transfer,
                                library=self.library_path if req.library else None)
        layer = A.find_edits_layer(self._stage())
        after = self.material(req.material.path, m.name)
        return {"saved": True, **record.to_dict(),
                "edits_layer": layer.realPath if layer is not None else None,
                "stored": after["stored"], "choice": after["choice"]}


def _choice_view(choice) -> dict:
    """A :class:`~brdf_usd.usd.large_edit.LibraryChoice` as the page shows it."""
    return {"library": str(choice.library), "original_weight": choice.original_weight,
            "materials": [{"name": n, "weight": w}
                          for n, w in zip(choice.materials, choice.weights, strict=True)]}
