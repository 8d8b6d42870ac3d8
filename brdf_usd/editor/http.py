"""The editor's transport: the page and JSON API over a :class:`.session.EditorSession`, its
access checks and routes (the request handler a :class:`.server.EditorServer` serves).

A stdlib :class:`~http.server.ThreadingHTTPServer` bound to 127.0.0.1 (a free port unless one
is given, :mod:`.server`) serves the page (``index.html``, ``editor.js``, ``editor.css`` beside
this module) and a small JSON API; the work behind it is :mod:`.session` (a *state* is
described in :mod:`.state`).

API (JSON in and out; errors are ``{"error": message}``):

``GET /api/materials``
    ``{"stage", "edits_layer", "materials": [{"path", "name", "file", "format", "models",
    "stale_models", "edited", "edit_model", "problem"}]}`` (``models``: fits that match the
    measured file).
``GET /api/material?prim=PATH[&model=NAME]``  (also ``library``: the editor's library path or
    null, ``choice``: the stored edit's library choice, ``interpolation``: ``{"sources", "t",
    "weights"}`` of an interpolated material)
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
    publish gate judge it; the model's albedo at the edited parameters, for information;
    ``null`` when the state carries ``"verdict": false``: the page asks for it apart, below),
    ``"applies_to"`` (what publish applies the edit to besides the previewed measurement: a
    state with ``"library": true`` gets the library choice Save would store, ``"choice": null``
    when the original is nearest; an interpolated material's state with ``"t"`` its sources'
    weights; else null), ``"residual"`` among the images (false colour up to
    ``"residual_max"``: with the state's
    ``"residual": "table"``, the default, |edited table - edited fit| per pixel; ``"edit"``,
    |edited fit - fit| as ``usdbrdf preview --residual edit``), ``"seconds"}``.
``POST /api/check``
    A state (and optionally ``"theta_i"`` degrees) -> ``{"plausibility"`` (as above),
    ``"slice": {"theta_i", "theta_o", "measured", "fit", "edited_fit", "edited"}}`` (rho in
    1/sr on the incident plane, the edited table being the one the verdict judges),
    ``"applies_to"`` (as above); a check
    asked for before a later preview arrived answers ``{"superseded": true}`` without work.
``POST /api/publish``
    Runs :func:`brdf_usd.usd.publish.publish` on the stage (in a child process: previews go
    on meanwhile) -> ``{"ok", "report"`` (the report's ``to_dict()``), ``"error"`` (the
    message that stopped it, e.g. a material whose edit fails the gate), ``"seconds"}``; a
    second publish while one runs answers 409.
``POST /api/save``
    A state -> stored through :func:`~brdf_usd.usd.ops.edit_stage`; the reply has the stored
    ``deltas``, ``edited`` parameters, ``blend``, ``edits_layer`` and the new ``stored`` state;
    with ``"library": true`` through the editor's library (as ``usdbrdf edit STAGE --library``,
    the stored ``library`` choice in the reply); an interpolated material's state with ``"t"``
    re-authors the interpolation (:func:`brdf_usd.usd.interpolate.reinterpolate_stage`).
``POST /api/quit``
    Stops the editor (:func:`.server.run_editor` returns 0).

A bad request (unknown prim, model, parameter or key, a value out of bounds, malformed or too
deeply nested JSON) answers HTTP 400 with the package's error message (it names the prim or
parameter and lists the valid choices), a body over :data:`MAX_BODY` 413; an unexpected failure
answers 500 with a one-line message; the server keeps running either way.

Access (as Jupyter does): each server makes a random token (:func:`secrets.token_urlsafe`). The
URL it prints and opens carries it once (``?token=...``; :func:`.server.run_editor` opens it
through a private 0600 page, so it is not on the browser's command line); a GET with a valid
token sets it as an HttpOnly, SameSite=Strict cookie (named after the port) and redirects (303)
to the same URL without it (opened from another site, a page that moves on by itself: browsers
do not send a Strict cookie after a cross-site redirect). Every page and API route then needs the
cookie: none answers 401, a wrong token 403 (compared in constant time). The Host header must
be this server's (no DNS rebinding), POSTs must be ``application/json`` with an Origin header
of this server's own origin, and every response forbids framing (``X-Frame-Options: DENY``,
CSP ``frame-ancestors 'none'``).
"""

from __future__ import annotations

import contextlib
import hmac
import html
import json
import sys
import traceback
from collections.abc import Mapping
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, parse_qsl, urlencode, urlsplit

from ..errors import (
    BrdfUsdError,
    OutputError,
    ParameterValueError,
    choices,
)
from ..files import jsonable
from .state import MAX_DEPTH, _depth, _huge_number, _reject_constant

#: Largest request body accepted (bytes); the deepest JSON nesting is :data:`.state.MAX_DEPTH`.
MAX_BODY = 1 << 20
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


def static_file(name: str) -> bytes:
    """The bytes of one of the page's files (package data beside this module)."""
    from importlib import resources

    try:
        return (resources.files(__package__) / name).read_bytes()
    except (ModuleNotFoundError, TypeError, FileNotFoundError):  # pragma: no cover
        return (Path(__file__).with_name(name)).read_bytes()

# -- HTTP ------------------------------------------------------------------------------------


class _Handler(BaseHTTPRequestHandler):
    server_version = "usdbrdf-editor"
    protocol_version = "HTTP/1.1"
    timeout = 60  # seconds a connection may stall (a slow body holds a thread no longer)

    # the .server.EditorServer this handler serves (set on the subclass made per server)
    editor: Any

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

    def send_error(self, code: int, message: str | None = None,
                   explain: str | None = None) -> None:
        """Errors the HTTP server answers itself (a malformed request line, an unsupported
        method, too many or too long headers): JSON with a status line and the security
        headers, as every other response."""
        if self.request_version == "HTTP/0.9":  # the request line was not understood
            self.request_version = "HTTP/1.0"
        self.close_connection = True
        short = self.responses.get(code, ("error", ""))[0]
        body = json.dumps({"error": message or short, "status": int(code)}).encode()
        with contextlib.suppress(OSError):
            self._send(code, body if code >= 200 and code not in (204, 304) else b"",
                       "application/json", {"Connection": "close"})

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
        huge = _huge_number(data)
        if huge is not None:
            raise ParameterValueError(f"{huge}: the number is beyond the range of a float")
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
        except PublishBusy as exc:
            self._error(HTTPStatus.CONFLICT, str(exc))
        except BrdfUsdError as exc:
            self.close_connection = want == "POST"  # the body may be left unread
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except Exception as exc:  # a bug: one line to the page and to stderr (-v: traceback)
            if self.editor.verbose:
                traceback.print_exc(file=sys.stderr)
            else:
                sys.stderr.write(f"editor: {method} {url.path} failed: "
                                 f"{type(exc).__name__}: {exc}\n")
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
        self.editor.generation += 1  # any check asked for before this one is superseded
        return self.editor.call(self.editor.session.preview, body)

    def api_check(self, body: Any) -> dict:
        return self.editor.check(body)

    def api_publish(self, body: Any) -> dict:
        return self.editor.publish()

    def api_save(self, body: Any) -> dict:
        return self.editor.call(self.editor.session.save, body)

    def api_quit(self, body: Any) -> dict:
        self.editor.quit_requested.set()
        return {"quitting": True}


class PublishBusy(OutputError):
    """A publish asked for while one runs (HTTP 409)."""


class _TooLarge(ParameterValueError):
    """A request body over :data:`MAX_BODY` (HTTP 413)."""


ROUTES = {
    "/api/materials": ("GET", _Handler.api_materials),
    "/api/material": ("GET", _Handler.api_material),
    "/api/preview": ("POST", _Handler.api_preview),
    "/api/check": ("POST", _Handler.api_check),
    "/api/save": ("POST", _Handler.api_save),
    "/api/publish": ("POST", _Handler.api_publish),
    "/api/quit": ("POST", _Handler.api_quit),
}
