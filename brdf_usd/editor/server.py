"""The interactive editor of ``usdbrdf edit STAGE``: a local web page over a stage's materials.

A stdlib :class:`~http.server.ThreadingHTTPServer` bound to 127.0.0.1 (a free port unless one
is given) serves the page (``index.html``, ``editor.js``, ``editor.css`` beside this module)
and a small JSON API. Everything it does goes through the pieces the CLI uses: discovery and
fits from :mod:`brdf_usd.usd`, edits as deltas (:func:`brdf_usd.edit.edit_deltas` /
:func:`~brdf_usd.edit.apply_deltas`), the share of the residual the transfer changes from
:class:`brdf_usd.edit.EditSession`, GLSL previews (:mod:`brdf_usd.render`, in a child process, see
:mod:`.render_worker`), the plausibility verdict of :mod:`brdf_usd.physics`, and Save is
:func:`brdf_usd.usd.ops.edit_stage` itself, so a save equals ``usdbrdf edit STAGE --material
PRIM --set ... --hue ...`` and lands in the stage's edits layer (never the asset's own layers).

API (JSON in and out; errors are ``{"error": message}``):

``GET /api/materials``
    ``{"stage", "edits_layer", "materials": [{"path", "name", "file", "format", "models",
    "stale_models", "edited", "edit_model", "problem"}]}`` (``models``: fits that match the
    measured file).
``GET /api/material?prim=PATH[&model=NAME]``
    The material, its fit (``model`` default: the edit's model, else ggx, else the first),
    ``parameters`` (the model's spec with the slider of each: ``"linear"``, ``"log"``, ``"hsl"``
    for perceptual colours with offset ranges, ``"rgb"`` for other colours) and ``stored``: the
    edit stored on the stage as a request *state* (below).
``POST /api/preview``
    A state -> ``{"images": {"edited", "analytic", "measured"}`` (PNG data URLs: the measured
    table edited, the model at the edited parameters, the measurement as it is),
    ``"edited"`` (parameters), ``"deltas"``, ``"swatches"``, ``"clamped_fraction"``,
    ``"blend"`` (the one used), ``"transfer"``, ``"eps"`` and ``"tau"`` (as the table edit
    uses them), ``"plausibility"`` (``{"edited": report, "model": report, "ok": bool}``: the
    verdict of the edited table itself, :func:`brdf_usd.physics.verdict`, as validate and the
    publish gate judge it; the model's albedo at the edited parameters, for information),
    ``"seconds"}``.
``POST /api/save``
    A state -> stored through :func:`~brdf_usd.usd.ops.edit_stage`; the reply has the stored
    ``deltas``, ``edited`` parameters, ``blend``, ``edits_layer`` and the new ``stored`` state.
``POST /api/quit``
    Stops the editor (:func:`run_editor` returns 0).

A *state* is what ``usdbrdf edit`` takes: ``{"prim", "model", "set": {scalar: value,
colour: [r, g, b]}, "hue": {colour: degrees}, "saturation": {colour: chroma offset},
"lightness": {colour: offset}, "blend": number | "auto", "transfer": "auto" | "ratio" |
"additive", "size": pixels}``: ``set`` values are
absolute, ``hue``/``saturation``/``lightness`` offsets against the fit (the stored colour
deltas); what it does not name keeps the stored edit's value, as on the command line.

A bad request (unknown prim, model, parameter or key, a value out of bounds, malformed or too
deeply nested JSON) answers HTTP 400 with the package's error message (it names the prim or
parameter and lists the valid choices), a body over :data:`MAX_BODY` 413; an unexpected failure
answers 500 with a one-line message; the server keeps running either way.

Access (as Jupyter does): each server makes a random token (:func:`secrets.token_urlsafe`). The
URL it prints and opens carries it once (``?token=...``; :func:`run_editor` opens it through a
private 0600 page, so it is not on the browser's command line); a GET with a valid token sets
it as an HttpOnly, SameSite=Strict cookie (named after the port) and redirects (303) to the
same URL without it (opened from another site, a page that moves on by itself: browsers do not
send a Strict cookie after a cross-site redirect). Every page and API route then needs the
cookie: none answers 401, a wrong token 403 (compared in constant time). The Host header must
be this server's (no DNS rebinding), POSTs must be ``application/json`` with an Origin header
of this server's own origin, and every response forbids framing (``X-Frame-Options: DENY``,
CSP ``frame-ancestors 'none'``).
"""

from __future__ import annotations

import base64
import contextlib
import hmac
import html
import json
import math
import secrets
import sys
import threading
import time
import traceback
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, parse_qsl, urlencode, urlsplit

from ..edit.deltas import OFFSETS
from ..edit.transfer import DEFAULT_TRANSFER, check_transfer
from ..errors import (
    BrdfUsdError,
    OutputError,
    ParameterValueError,
    RenderError,
    UnknownParameterError,
    choices,
)
from ..files import jsonable

#: Preview size in pixels, and the sizes a request may ask for.
DEFAULT_SIZE = 192
SIZE_RANGE = (32, 512)
#: Keys a request state may have.
STATE_KEYS = ("prim", "model", "set", "hue", "saturation", "lightness", "blend", "transfer",
              "size")
#: Largest request body accepted (bytes), and the deepest JSON nesting.
MAX_BODY = 1 << 20
MAX_DEPTH = 16
#: Every response: no framing (clickjacking), nothing but the page's own files and data: images,
#: no referrer (the token URL never leaks).
SECURITY_HEADERS = {
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": ("default-src 'self'; img-src 'self' data:; object-src 'none'; "
                                "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"),
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-store",
}
#: The page's files, beside this module.
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/editor.js": ("editor.js", "text/javascript; charset=utf-8"),
    "/editor.css": ("editor.css", "text/css; charset=utf-8"),
}
#: Interfaces where the Host header must name this server.
LOOPBACK = ("127.0.0.1", "localhost", "::1")
#: Largest chroma offset a saturation slider reaches (OkLCh chroma of sRGB is below ~0.33).
MAX_CHROMA = 0.4


def static_file(name: str) -> bytes:
    """The bytes of one of the page's files (package data beside this module)."""
    from importlib import resources

    try:
        return (resources.files(__package__) / name).read_bytes()
    except (ModuleNotFoundError, TypeError, FileNotFoundError):  # pragma: no cover
        return (Path(__file__).with_name(name)).read_bytes()


def srgb_hex(rgb) -> str:
    """A linear Rec.709 colour as a display ``#rrggbb`` (sRGB transfer, clipped to [0, 1])."""
    out = []
    for v in rgb:
        v = min(1.0, max(0.0, float(v))) if math.isfinite(float(v)) else 0.0
        s = 12.92 * v if v <= 0.0031308 else 1.055 * v ** (1 / 2.4) - 0.055
        out.append(round(s * 255))
    return "#" + "".join(f"{c:02x}" for c in out)


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterValueError(f"{where}: {value!r} is not a number")
    v = float(value)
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


class _Request:
    """A checked state: the material, its base fit, the deltas and edited parameters."""

    def __init__(self, material, sha256, base, model, deltas, edited, blend, size, transfer):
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
    """

    def __init__(self, stage_path: str, size: int = DEFAULT_SIZE):
        from ..usd.stage import open_stage, select_materials

        self.stage_path = str(stage_path)
        self.size = int(size)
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
            self._verdict(req, self._editor_for(req), 0.0)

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
        }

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
        size = body.get("size", self.size)
        if (isinstance(size, bool) or not isinstance(size, int)
                or not SIZE_RANGE[0] <= size <= SIZE_RANGE[1]):
            raise ParameterValueError(
                f"'size' {size!r} must be a whole number of pixels in [{SIZE_RANGE[0]}, "
                f"{SIZE_RANGE[1]}]")
        try:
            edited = m.check(apply_deltas(m, base.params, deltas))
        except UnknownParameterError:
            raise
        except BrdfUsdError as exc:
            raise ParameterValueError(f"{mat.path}: {exc}") from None
        return _Request(mat, sha, base, m, deltas, edited, blend, size, transfer)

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

    def _verdict(self, req: _Request, editor, blend: float):
        """The plausibility verdict (:func:`brdf_usd.physics.verdict`) of the edited table
        itself, as ``usdbrdf edit``, validate and the publish gate judge it (the source's
        reciprocity error measured once per table)."""
        from ..physics import reciprocity_error, verdict

        key = (str(req.material.require_file()), req.sha256)
        if self._source_rec is None or self._source_rec[0] != key:
            self._source_rec = (key, reciprocity_error(editor.measured))
        return verdict(editor.apply(req.edited, blend), source_reciprocity=self._source_rec[1])

    def preview(self, body: Any) -> dict:
        """``POST /api/preview``."""
        from ..edit import auto_blend
        from ..physics import plausibility
        from ..render.previews import Shading

        t0 = time.perf_counter()
        req = self.request(body, fresh=False)
        editor = self._editor_for(req)
        fraction = editor.clamped_fraction(req.edited)
        blend = auto_blend(fraction) if req.blend == "auto" else float(req.blend)
        name = req.model.name
        shading = Shading.for_editor(editor, req.edited, blend)
        edited_report = self._verdict(req, editor, blend)
        model_report = plausibility(name, req.edited, reciprocity=False)  # for information
        file = str(req.material.require_file())
        images: dict[str, str | None] = {"edited": None, "analytic": None, "measured": None}
        render_error = None
        original_key = (file, req.sha256, req.size)
        how = (shading.transfer, list(shading.eps_rho), shading.tau)
        shadings = [("edited", name, req.base.params, req.edited, blend, *how),
                    ("analytic", name, req.edited, None, 0.0, *how)]
        if original_key not in self._originals:
            shadings.append(("measured", name, None, None, 0.0, *how))
        try:
            pngs, _device = self.renderer.render({
                "file": file, "sha256": req.sha256, "size": req.size, "exposure": 0.0,
                "shadings": shadings})
        except RenderError as exc:
            render_error = str(exc)
        else:
            urls = ["data:image/png;base64," + base64.b64encode(p).decode("ascii")
                    for p in pngs]
            images["edited"], images["analytic"] = urls[0], urls[1]
            if len(urls) > 2:
                if len(self._originals) > 8:
                    self._originals.clear()
                self._originals[original_key] = urls[2]
            images["measured"] = self._originals.get(original_key)
        swatches = {p.name: {"fit": srgb_hex(req.base.params[p.name]),
                             "edited": srgb_hex(req.edited[p.name])}
                    for p in req.model.parameters if p.kind == "colour"}
        return {
            "prim": req.material.path, "model": name, "images": images,
            "render_error": render_error, "edited": req.edited, "deltas": req.deltas,
            "fit": req.base.params, "swatches": swatches, "clamped_fraction": fraction,
            "blend": blend, "blend_mode": "auto" if req.blend == "auto" else "fixed",
            "transfer": req.transfer, "eps": list(shading.eps_rho), "tau": shading.tau,
            "plausibility": {"edited": edited_report.to_dict(), "model": model_report.to_dict(),
                             "ok": edited_report.ok},
            "size": req.size, "seconds": time.perf_counter() - t0,
        }

    def save(self, body: Any) -> dict:
        """``POST /api/save``: the whole state through :func:`brdf_usd.usd.ops.edit_stage`."""
        from ..usd import author as A
        from ..usd import ops

        req = self.request(body)  # every check before anything is written
        m = req.model
        sets, offsets = {}, {k: {} for k in OFFSETS}
        for p in m.parameters:
            if p.kind == "colour" and p.space == "perceptual" and p.name in req.deltas:
                for key, v in zip(OFFSETS, req.deltas[p.name], strict=True):
                    offsets[key][p.name] = v
            else:  # the edited value (the fit's own value clears a stored delta)
                sets[p.name] = req.edited[p.name]
        record = ops.edit_stage(self.stage_path, req.material.path, m.name, sets,
                                offsets["hue"], offsets["saturation"], offsets["lightness"],
                                req.blend, req.transfer)
        layer = A.find_edits_layer(self._stage())
        after = self.material(req.material.path, m.name)
        return {"saved": True, **record.to_dict(),
                "edits_layer": layer.realPath if layer is not None else None,
                "stored": after["stored"]}


# -- HTTP ------------------------------------------------------------------------------------


class _Handler(BaseHTTPRequestHandler):
    server_version = "usdbrdf-editor"
    protocol_version = "HTTP/1.1"
    timeout = 60  # seconds a connection may stall (a slow body holds a thread no longer)

    # the EditorServer this handler serves (set on the subclass made per server)
    editor: EditorServer

    def log_message(self, format: str, *args) -> None:
        if self.editor.verbose:
            sys.stderr.write(f"editor: {self.address_string()} {format % args}\n")

    # -- responses -------------------------------------------------------------------------

    def _send(self, status: int, body: bytes, content_type: str | None,
              headers: Mapping[str, str] | None = None) -> None:
        self.send_response(status)
        if content_type:
            self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        for k, v in {**SECURITY_HEADERS, **(headers or {})}.items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, data: Any) -> None:
        body = json.dumps(data, default=jsonable, allow_nan=False).encode()
        self._send(status, body, "application/json")

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message, "status": status})

    # -- checks ----------------------------------------------------------------------------

    def _host_ok(self) -> bool:
        """On a loopback interface, only this server's own names (no DNS rebinding); bound to
        another interface on purpose, any name that reaches it."""
        if self.editor.host not in LOOPBACK:
            return True
        host = (self.headers.get("Host") or "").strip().lower()
        port = self.editor.port
        return host in {f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}",
                        f"{self.editor.host}:{port}"}

    def _token_ok(self, given: str) -> bool:
        return hmac.compare_digest(given.encode("utf-8", "replace"),
                                   self.editor.token.encode("ascii"))

    def _cookie_token(self) -> str | None:
        """This server's token cookie, if the request has one."""
        name = self.editor.cookie_name
        for header in self.headers.get_all("Cookie") or ():
            for part in header.split(";"):
                key, eq, value = part.strip().partition("=")
                if eq and key == name:
                    return value.strip().strip('"')
        return None

    def _authorized(self, method: str, url) -> bool:
        """The token rules (module docstring); answers the request itself when it is not
        authorized or is the token exchange (False)."""
        query = parse_qsl(url.query, keep_blank_values=True)
        given = [v for k, v in query if k == "token"]
        if given and method == "GET":
            if not all(self._token_ok(v) for v in given):
                self._error(HTTPStatus.FORBIDDEN, "wrong editor token; open the URL that "
                            "`usdbrdf edit` printed")
                return False
            rest = urlencode([(k, v) for k, v in query if k != "token"], safe="/")
            cookie = (f"{self.editor.cookie_name}={self.editor.token}; Path=/; HttpOnly; "
                      "SameSite=Strict")
            clean = url.path + (f"?{rest}" if rest else "")
            if (self.headers.get("Sec-Fetch-Site") or "").lower() == "cross-site":
                # opened from elsewhere (the 0600 file run_editor opens): a browser does not
                # send a Strict cookie after a cross-site redirect, so the page moves on itself
                link = html.escape(clean, quote=True)
                page = (f'<!doctype html><meta http-equiv="refresh" content="0;url={link}">'
                        f'<a href="{link}">Open the editor</a>').encode()
                self._send(HTTPStatus.OK, page, "text/html; charset=utf-8",
                           {"Set-Cookie": cookie})
            else:
                self._send(HTTPStatus.SEE_OTHER, b"", None,
                           {"Location": clean, "Set-Cookie": cookie})
            return False
        token = self._cookie_token()
        if token is None:
            self._error(HTTPStatus.UNAUTHORIZED, "the editor needs its token: open the URL "
                        "that `usdbrdf edit` printed (it carries ?token=...)")
            return False
        if not self._token_ok(token):
            self._error(HTTPStatus.FORBIDDEN, "wrong editor token; open the URL that "
                        "`usdbrdf edit` printed")
            return False
        if method == "POST":
            origin = (self.headers.get("Origin") or "").strip().lower()
            own = "http://" + (self.headers.get("Host") or "").strip().lower()
            if origin != own:
                self._error(HTTPStatus.FORBIDDEN, f"POST from Origin {origin or None!r}: only "
                            f"the editor's own page ({own}) may post")
                return False
        return True

    def _body(self) -> Any:
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if ctype != "application/json":
            raise ParameterValueError(
                f"POST {self.path}: Content-Type must be application/json, got {ctype or None!r}")
        if self.headers.get("Transfer-Encoding"):
            raise ParameterValueError(f"POST {self.path}: give Content-Length, not "
                                      "Transfer-Encoding")
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            raise ParameterValueError("Content-Length is not a number") from None
        if length > MAX_BODY or length < 0:
            raise _TooLarge(f"request body of {length} bytes: the editor takes 0 to {MAX_BODY}")
        raw = self.rfile.read(length) if length > 0 else b""
        if not raw.strip():
            return {}
        try:
            data = json.loads(raw, parse_constant=_reject_constant)
        except RecursionError:
            data = None
        except (ValueError, UnicodeDecodeError) as exc:
            raise ParameterValueError(f"POST {self.path}: the body is not valid JSON ({exc})"
                                      ) from None
        if data is None or _depth(data) > MAX_DEPTH:
            raise ParameterValueError(f"POST {self.path}: the body's JSON nests deeper than "
                                      f"{MAX_DEPTH} levels")
        return data

    # -- routing ---------------------------------------------------------------------------

    def do_HEAD(self) -> None:
        self._dispatch("GET")

    def do_GET(self) -> None:
        self._dispatch("GET")

    def do_POST(self) -> None:
        self._dispatch("POST")

    def _dispatch(self, method: str) -> None:
        if not self._host_ok():
            self.close_connection = True
            self._error(HTTPStatus.FORBIDDEN, f"Host {self.headers.get('Host')!r} is not this "
                        f"editor ({self.editor.base_url})")
            return
        url = urlsplit(self.path)
        if not self._authorized(method, url):
            self.close_connection = method == "POST"  # its body is not read
            return
        route = ROUTES.get(url.path)
        if route is None and method == "GET" and url.path in STATIC:
            name, ctype = STATIC[url.path]
            self._send(HTTPStatus.OK, static_file(name), ctype)
            return
        if route is None:
            valid = sorted({*ROUTES, *STATIC})
            self.close_connection = method == "POST"
            self._error(HTTPStatus.NOT_FOUND, f"no such page {url.path!r}; valid: {choices(valid)}")
            return
        want, action = route
        if method != want:
            self.close_connection = method == "POST"
            self._error(HTTPStatus.METHOD_NOT_ALLOWED, f"{url.path} takes {want}, not {method}")
            return
        try:
            if want == "POST":
                data = action(self, self._body())
            else:
                query = {k: v[-1] for k, v in parse_qs(url.query).items()}
                data = action(self, query)
        except _TooLarge as exc:
            self.close_connection = True
            self._error(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, str(exc))
        except BrdfUsdError as exc:
            self.close_connection = want == "POST"  # the body may be left unread
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except Exception as exc:  # a bug: one line to the page, the traceback to stderr
            traceback.print_exc(file=sys.stderr)
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR,
                        f"internal error: {type(exc).__name__}: {exc}")
        else:
            self._json(HTTPStatus.OK, data)

    # -- API -------------------------------------------------------------------------------

    def api_materials(self, query: dict) -> dict:
        return self.editor.call(self.editor.session.materials)

    def api_material(self, query: dict) -> dict:
        unknown = [k for k in query if k not in ("prim", "model")]
        if unknown:
            raise ParameterValueError(f"unknown query parameter {unknown[0]!r}; valid: "
                                      f"{choices(('prim', 'model'))}")
        return self.editor.call(self.editor.session.material, query.get("prim"),
                                query.get("model") or None)

    def api_preview(self, body: Any) -> dict:
        return self.editor.call(self.editor.session.preview, body)

    def api_save(self, body: Any) -> dict:
        return self.editor.call(self.editor.session.save, body)

    def api_quit(self, body: Any) -> dict:
        self.editor.quit_requested.set()
        return {"quitting": True}


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


class _TooLarge(ParameterValueError):
    """A request body over :data:`MAX_BODY` (HTTP 413)."""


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


ROUTES = {
    "/api/materials": ("GET", _Handler.api_materials),
    "/api/material": ("GET", _Handler.api_material),
    "/api/preview": ("POST", _Handler.api_preview),
    "/api/save": ("POST", _Handler.api_save),
    "/api/quit": ("POST", _Handler.api_quit),
}


class _HTTPServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = False

    def handle_error(self, request, client_address) -> None:
        """A client that went away is no error; anything else, one line on stderr."""
        exc = sys.exc_info()[1]
        if not isinstance(exc, (ConnectionError, TimeoutError)):
            sys.stderr.write(f"editor: request from {client_address[0]} failed: "
                             f"{type(exc).__name__}: {exc}\n")


class EditorServer:
    """The editor's web server on one stage (for :func:`run_editor` and tests).

    Parameters
    ----------
    stage_path : the stage; a missing stage or one without measured materials is a
        :class:`~brdf_usd.errors.StageError` here, before anything listens.
    material : a measured material's prim path the page opens first (checked likewise).
    port : 0 for a free port.
    host : the interface (127.0.0.1: only this machine).
    size : preview size in pixels.
    verbose : log each request to stderr.

    >>> with EditorServer("shot.usda") as server:                 # doctest: +SKIP
    ...     print(server.url)
    """

    def __init__(self, stage_path: str, material: str | None = None, port: int = 0,
                 host: str = "127.0.0.1", size: int = DEFAULT_SIZE, verbose: bool = False):
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ParameterValueError(f"port {port!r} must be 0 (any free port) to 65535")
        if not SIZE_RANGE[0] <= int(size) <= SIZE_RANGE[1]:
            raise ParameterValueError(f"preview size {size} must be in [{SIZE_RANGE[0]}, "
                                      f"{SIZE_RANGE[1]}]")
        self.session = EditorSession(stage_path, size)
        if material is not None:
            from ..usd.stage import get_material

            get_material(self.session._stage(), material)
        self.material = material
        self.host = host
        self.verbose = verbose
        self.quit_requested = threading.Event()
        #: The secret the printed URL carries and the cookie then holds (module docstring).
        self.token = secrets.token_urlsafe(32)
        self._want_port = int(port)
        self._httpd: _HTTPServer | None = None
        self._port: int | None = None  # kept after stop, for requests still in flight
        self._thread: threading.Thread | None = None
        self._work = ThreadPoolExecutor(max_workers=1, thread_name_prefix="usdbrdf-editor")

    @property
    def port(self) -> int:
        if self._port is None:
            raise OutputError("the editor server is not started")
        return self._port

    @property
    def base_url(self) -> str:
        """The page's address without the token."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def url(self) -> str:
        """The address to print and open: carries the token (and ``prim=`` when a material was
        given)."""
        query = {"token": self.token}
        if self.material:
            query["prim"] = self.material
        return self.base_url + "?" + urlencode(query, safe="/")

    @property
    def cookie_name(self) -> str:
        """The token cookie's name (cookies are shared across ports: one per editor)."""
        return f"usdbrdf-editor-{self.port}"

    def call(self, fn, *args):
        """Run ``fn(*args)`` on the editor's one work thread (stage and caches are not
        thread-safe); exceptions pass through."""
        return self._work.submit(fn, *args).result()

    def start(self) -> EditorServer:
        """Listen and serve on a background thread; returns ``self``."""
        if self._httpd is not None:
            return self
        handler = type("Handler", (_Handler,), {"editor": self})
        try:
            self._httpd = _HTTPServer((self.host, self._want_port), handler)
        except OSError as exc:
            raise OutputError(
                f"editor: cannot listen on {self.host}:{self._want_port} ({exc.strerror}); "
                "give another port, or 0 for a free one") from None
        self._port = int(self._httpd.server_address[1])
        self.session.renderer.start()
        self._work.submit(self.session.warm, self.material)
        self._thread = threading.Thread(target=self._httpd.serve_forever,
                                        name="usdbrdf-editor-http", daemon=True)
        self._thread.start()
        return self

    def wait(self, timeout: float | None = None) -> bool:
        """Block until ``POST /api/quit`` (True) or ``timeout`` seconds (False)."""
        return self.quit_requested.wait(timeout)

    def stop(self) -> None:
        """Stop serving and release the renderer; safe to call twice."""
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        self._work.shutdown(wait=True)
        self.session.close()

    def __enter__(self) -> EditorServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def run_editor(stage_path: str, material: str | None = None, port: int = 0,
               open_browser: bool = True, host: str = "127.0.0.1") -> int:
    """Serve the editor of a stage until Ctrl-C or ``POST /api/quit``; returns the exit code.

    Prints the page's URL (and opens it in the default browser with ``open_browser``). A bad
    stage, material or port raises a :class:`~brdf_usd.errors.BrdfUsdError` subclass before
    anything listens (the CLI prints it as one line, exit 2).
    """
    server = EditorServer(stage_path, material, port, host).start()
    opened = None
    try:
        print(f"usdbrdf editor: {server.url}  (Ctrl-C to stop)", flush=True)
        if open_browser:
            with contextlib.suppress(Exception):
                opened = open_in_browser(server.url)
        while not server.wait(0.5):
            pass
    except KeyboardInterrupt:
        print("", flush=True)
    finally:
        server.stop()
        if opened is not None:
            import shutil

            shutil.rmtree(opened, ignore_errors=True)
    return 0


def open_in_browser(url: str) -> Path:
    """Open ``url`` in the default browser through a private page that redirects to it (mode
    0600 in a folder of its own, as Jupyter does), so that the token is never on the browser's
    command line, which every local user can read; returns the folder (remove it after)."""
    import os
    import tempfile
    import webbrowser

    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    try:  # under the home folder: sandboxed browsers (snap) cannot read another /tmp
        cache.mkdir(mode=0o700, parents=True, exist_ok=True)
        folder = Path(tempfile.mkdtemp(prefix="usdbrdf-editor-", dir=cache))
    except OSError:
        folder = Path(tempfile.mkdtemp(prefix="usdbrdf-editor-"))
    page = folder / "open.html"
    link = html.escape(url, quote=True)
    fd = os.open(page, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(f'<!doctype html><meta charset="utf-8">'
                f'<meta http-equiv="refresh" content="0;url={link}">'
                f'<title>usdbrdf editor</title><a href="{link}">Open the usdbrdf editor</a>\n')
    webbrowser.open(page.as_uri())
    return folder
