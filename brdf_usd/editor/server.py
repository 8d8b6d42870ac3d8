"""The editor's web server: :class:`EditorServer` serves the page and the JSON API
(:mod:`.http`, where the API and the access rules are described) on a background thread, runs
a session's work on one work thread and its checks on another, publishes in a child process,
and :func:`run_editor` serves until Ctrl-C or ``POST /api/quit``, having opened the page
through a private file (:func:`open_in_browser`).
"""

from __future__ import annotations

import contextlib
import html
import secrets
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from http.server import ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import urlencode

from ..errors import OutputError, ParameterValueError
from .http import PublishBusy, _Handler
from .session import EditorSession
from .state import DEFAULT_SIZE, SIZE_RANGE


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
    library : a library (``usdbrdf db build``) edits may be made through; not a library: a
        :class:`~brdf_usd.errors.DatabaseError` here, before anything listens.

    >>> with EditorServer("shot.usda") as server:                 # doctest: +SKIP
    ...     print(server.url)
    """

    def __init__(self, stage_path: str, material: str | None = None, port: int = 0,
                 host: str = "127.0.0.1", size: int = DEFAULT_SIZE, verbose: bool = False,
                 library: str | None = None):
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ParameterValueError(f"port {port!r} must be 0 (any free port) to 65535")
        if not SIZE_RANGE[0] <= int(size) <= SIZE_RANGE[1]:
            raise ParameterValueError(f"preview size {size} must be in [{SIZE_RANGE[0]}, "
                                      f"{SIZE_RANGE[1]}]")
        self.session = EditorSession(stage_path, size, library=library)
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
        #: Bumped by each preview: a check asked for before it is skipped (superseded).
        self.generation = 0
        # the numbers of a check (verdict, slice) on a thread of their own
        self._checks = ThreadPoolExecutor(max_workers=1, thread_name_prefix="usdbrdf-check")
        # publishes run in a child process (.publish_worker), one at a time, waited for on
        # the request's own thread: the work thread goes on answering previews
        self._publishing = threading.Lock()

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

    def check(self, body: Any) -> dict:
        """``POST /api/check``: the state read on the work thread, the numbers on the check
        thread (previews go on meanwhile); superseded (skipped, or stopped between its steps)
        once a later preview arrives."""
        asked = self.generation

        def superseded() -> bool:
            return self.generation != asked

        def prepare():
            return None if superseded() else self.session.prepare_check(body)

        prepared = self.call(prepare)
        if prepared is None:
            return {"superseded": True}
        return self._checks.submit(self.session.run_check, prepared, superseded).result()

    def publish(self) -> dict:
        """Publish the stage (:meth:`.EditorSession.publish`, in a child process);
        :class:`PublishBusy` while another publish runs."""
        if not self._publishing.acquire(blocking=False):
            raise PublishBusy("a publish of this stage is already running; wait for its report")
        try:
            return self.session.publish()
        finally:
            self._publishing.release()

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
        self._checks.shutdown(wait=True)
        self.session.close()

    def __enter__(self) -> EditorServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def run_editor(stage_path: str, material: str | None = None, port: int = 0,
               open_browser: bool = True, host: str = "127.0.0.1",
               library: str | None = None) -> int:
    """Serve the editor of a stage until Ctrl-C or ``POST /api/quit``; returns the exit code.

    Prints the page's URL (and opens it in the default browser with ``open_browser``). A bad
    stage, material, port or library raises a :class:`~brdf_usd.errors.BrdfUsdError` subclass before
    anything listens (the CLI prints it as one line, exit 2).
    """
    server = EditorServer(stage_path, material, port, host, library=library).start()
    opened = None
    try:
        print(f"usdbrdf editor: {server.url}  (Ctrl-C to stop)", flush=True)
        if open_browser:
            with contextlib.suppress(Exception):
                opened = open_in_browser(server.url)
        while not server.wait(0.5):
            pass
    except KeyboardInterrupt:  # the CLI says "interrupted", exit 130, once all is stopped
        raise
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
