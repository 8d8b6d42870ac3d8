"""The editor's previews and checks: the images of a state (:meth:`Previews.preview`, drawn by
the render child, :mod:`.render_worker`), the plausibility verdict of the table publish writes
(:func:`brdf_usd.physics.verdict` of :meth:`Previews.table`, through
:func:`brdf_usd.usd.ops.edited_table`) with the incident-plane BRDF slice, in a request of its
own (:meth:`Previews.check`), and what publish applies the edit to besides the previewed
measurement (:meth:`Previews.applies_to`).

:class:`Previews` is a part of :class:`.session.EditorSession` (its base class): it uses the
session's checked states (:meth:`~.session.EditorSession.request`), renderer, library and
caches, and keeps the material's :class:`~brdf_usd.edit.EditSession` (:meth:`Previews._editor_for`).
"""

from __future__ import annotations

import base64
import json
import math
import time
from collections.abc import Mapping
from typing import Any

from ..errors import ParameterValueError, RenderError, choices
from .state import Request, _pop_flag, _pop_number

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


class Previews:
    """Previews and checks of request states (module docstring); a base of
    :class:`.session.EditorSession`."""

    def applies_to(self, req: Request, choice=None) -> dict | None:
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

    def choice(self, req: Request):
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

    def table(self, req: Request, editor, choice=None):
        """The edited table publish writes for the state (:func:`brdf_usd.usd.ops.
        edited_table`: an RGL lobe edit re-placed, the library choice or the interpolation
        blended in), with the material's :class:`~brdf_usd.edit.EditSession` ``editor``
        reused; ``choice``: the state's :meth:`choice`."""
        from ..usd.ops import edited_table

        fit_error = req.base.error if req.base.metric == "log" else None
        return edited_table(editor.measured, req.model.name, req.base.params, fit_error,
                            req.edited, req.blend, req.transfer, choice, session=editor)

    def _editor_for(self, req: Request):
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

    def _verdict(self, req: Request, editor, choice=None):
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


def _choice_view(choice) -> dict:
    """A :class:`~brdf_usd.usd.large_edit.LibraryChoice` as the page shows it."""
    return {"library": str(choice.library), "original_weight": choice.original_weight,
            "materials": [{"name": n, "weight": w}
                          for n, w in zip(choice.materials, choice.weights, strict=True)]}
