"""The editor's domain: a stage's measured materials, their stored edits, saves and publishes,
on top of its previews and checks (:mod:`.previews`, the base of :class:`EditorSession`) and the
request states those take (:mod:`.state`, where a *state* is described).

Everything goes through the pieces the CLI uses: discovery and fits from :mod:`brdf_usd.usd`,
edits as deltas (:func:`brdf_usd.edit.edit_request` / :func:`~brdf_usd.edit.apply_deltas`), Save
is :func:`brdf_usd.usd.ops.edit_stage` itself, so a save equals ``usdbrdf edit STAGE --material
PRIM --set ... --hue ...`` and lands in the stage's edits layer (never the asset's own layers),
and Publish is :func:`brdf_usd.usd.publish.publish` (in a child process, see
:mod:`.publish_worker`). The transport is :mod:`.http`, served by :mod:`.server`.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

from ..edit.deltas import OFFSETS
from ..errors import BrdfUsdError, ParameterValueError, choices
from .previews import Previews, _choice_view, srgb_hex
from .state import DEFAULT_SIZE, Request, parse_state, stored_state

#: Largest chroma offset a saturation slider reaches (OkLCh chroma of sRGB is below ~0.33).
MAX_CHROMA = 0.4


class EditorSession(Previews):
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
        stored, problem = stored_state(mat, base, edit)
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

    # -- a state ---------------------------------------------------------------------------

    def request(self, body: Any, fresh: bool = True) -> Request:
        """Check a state and resolve its edited parameters as ``ops.edit_stage`` does
        (:func:`.state.parse_state`); ``fresh``: the stage reopened first (:meth:`_stage`)."""
        return parse_state(body, lambda prim: self._material(prim, fresh),
                           self.library is not None, self.size)

    # -- saving ----------------------------------------------------------------------------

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

