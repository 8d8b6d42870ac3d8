"""The editor's preview renderer: a child process that owns its own OpenGL context.

An EGL context is current in the thread that created it, and the process's one context
(:func:`brdf_usd.render.context.get_context`) may already belong to another thread of the
process (a script or a test that rendered before the editor started); the HTTP server answers
each request on a thread of its own. So the GLSL previews are rendered in a child process,
``python -m brdf_usd.editor.render_worker`` (no inherited GL or thread state), that loads the
measured table itself, keeps its renderers, and answers one job at a time over its
stdin/stdout (length-prefixed pickles between this package's own two processes):

- job: ``{"file", "sha256", "size", "exposure", "shadings": [(shade, model, fit, edited,
  blend, transfer, eps, tau[, energy]), ...], "residual": (a, b) | None, "no_png": [index, ...]}``
  (parameters as plain dicts, eps as 3 floats; ``residual``: two indices into the shadings;
  ``no_png``: shadings drawn for the residual only);
- reply: ``{"ok": True, "png": [bytes, ...], "device": GL_RENDERER, "residual_max": float |
  None}`` or ``{"ok": False, "error": message}``. With ``residual``, the last PNG is the
  per-pixel |luminance(a) - luminance(b)| of those two renders in false colour, scaled to
  its 99.5th percentile ``residual_max`` (as the contact sheet's residual column).

A parameter change is a uniform update: the table is uploaded once per file and size.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import struct
import subprocess
import sys
import threading

from ..errors import BrdfUsdError, RenderError

#: Seconds a render job may take before the child is restarted.
JOB_TIMEOUT = 120.0


def _display_png(pixels) -> bytes:
    from ..render.images import png_bytes

    return png_bytes(pixels)


def _png_bytes(image, exposure: float) -> bytes:
    """Linear (H, W, 4) -> sRGB 8-bit PNG bytes, through the package's OCIO display path."""
    from ..render.images import png_bytes, to_display

    return png_bytes(to_display(image, exposure))


#: Levels of the residual's false-colour map (the PNG has 8 bits a channel).
RESIDUAL_LEVELS = 256


def residual_image(a, b) -> tuple:
    """(display sRGB uint8 (H, W, 3) false-colour picture, scale) of |luminance(a) -
    luminance(b)| per pixel of two linear renders, scaled to its 99.5th percentile (the
    contact sheet's residual column: :func:`brdf_usd.render.sheet.false_colour` and
    ``robust_max``), black around the sphere. The map is made once per image as a table of
    :data:`RESIDUAL_LEVELS` display colours (through the package's OCIO display path) and
    looked up per pixel."""
    import numpy as np

    from ..colour import luminance
    from ..render.images import to_display
    from ..render.sheet import false_colour, robust_max

    res = np.abs(luminance(a[..., :3]) - luminance(b[..., :3]))
    vmax = robust_max([res])
    levels = np.linspace(0.0, vmax, RESIDUAL_LEVELS)
    lut = to_display(false_colour(levels, vmax)[None].astype(np.float32))[0]
    index = np.clip(np.rint(res * ((RESIDUAL_LEVELS - 1) / vmax)), 0, RESIDUAL_LEVELS - 1)
    picture = lut[np.nan_to_num(index).astype(np.intp)]
    cover = np.clip(np.asarray(a[..., 3:4], np.float32), 0.0, 1.0)  # the sphere's coverage
    return np.rint(picture * cover).astype(np.uint8), float(vmax)


def serve(conn, warm_size: int = 0) -> None:
    """The child's loop: render jobs until the pipe closes or ``None`` arrives.

    ``conn`` has ``recv()`` and ``send(obj)`` (:class:`_Pipe` over the child's stdin/stdout);
    with ``warm_size`` a renderer of that size is made (and a frame drawn) before the first job.
    """
    from ..measured import load
    from ..render.previews import Renderer, Shading

    tables: dict[tuple[str, str], object] = {}
    renderers: dict[int, Renderer] = {}
    if warm_size:  # make the context and compile while the page loads
        with contextlib.suppress(Exception):
            renderers[warm_size] = Renderer(warm_size)
            renderers[warm_size].render(Shading("analytic", "ggx"))
    try:
        while True:
            try:
                job = conn.recv()
            except (EOFError, OSError):
                break
            if job is None:
                break
            try:
                key = (job["file"], job["sha256"])
                measured = tables.get(key)
                if measured is None and key[0]:
                    tables.clear()  # one material's table at a time
                    measured = tables[key] = load(job["file"])
                size = int(job["size"])
                r = renderers.get(size)
                if r is None:
                    if len(renderers) > 2:
                        for old in renderers.values():
                            old.release()
                        renderers.clear()
                    r = renderers[size] = Renderer(size)
                pngs, images = [], []
                no_png = set(job.get("no_png") or ())
                for i, (shade, model, fit, edited, blend, transfer, eps, tau, *energy) in (
                        enumerate(job["shadings"])):
                    q = energy[0] if energy else None  # the edit's energy factors
                    shading = Shading(shade, model, fit, edited, float(blend),
                                      None if shade == "analytic" else measured,
                                      transfer=transfer, eps=tuple(eps), tau=float(tau),
                                      energy=None if q is None else tuple(map(tuple, q)))
                    images.append(r.render(shading))
                    if i not in no_png:
                        pngs.append(_png_bytes(images[-1], float(job["exposure"])))
                vmax = None
                if job.get("residual") is not None:
                    a, b = job["residual"]
                    picture, vmax = residual_image(images[a], images[b])
                    pngs.append(_display_png(picture))
                conn.send({"ok": True, "png": pngs, "device": r.device, "residual_max": vmax})
            except BrdfUsdError as exc:
                conn.send({"ok": False, "error": str(exc)})
            except Exception as exc:  # reported to the page; the child keeps serving
                conn.send({"ok": False, "error": f"{type(exc).__name__}: {exc}"})
    finally:
        for r in renderers.values():
            with contextlib.suppress(Exception):
                r.release()


class _Pipe:
    """Length-prefixed pickles over two binary streams (the child's stdin and stdout)."""

    def __init__(self, reader, writer):
        self.reader, self.writer = reader, writer

    def send(self, obj) -> None:
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        self.writer.write(struct.pack("<Q", len(data)) + data)
        self.writer.flush()

    def _read(self, n: int) -> bytes:
        chunks, left = [], n
        while left:
            chunk = self.reader.read(left)
            if not chunk:
                raise EOFError("the other end closed the pipe")
            chunks.append(chunk)
            left -= len(chunk)
        return b"".join(chunks)

    def recv(self):
        (n,) = struct.unpack("<Q", self._read(8))
        return pickle.loads(self._read(n))

    def poll(self, timeout: float) -> bool:
        """Whether a reply is ready within ``timeout`` seconds (always True without select)."""
        try:
            import select

            ready, _, _ = select.select([self.reader], [], [], timeout)
        except (ImportError, OSError, ValueError):  # pragma: no cover - pipes on Windows
            return True
        return bool(ready)


class RenderProcess:
    """The parent's handle on the render child (``python -m brdf_usd.editor.render_worker``):
    started on demand, restarted if it dies. Its stderr is the parent's."""

    def __init__(self, warm_size: int = 0) -> None:
        self.warm_size = int(warm_size)
        self._proc: subprocess.Popen | None = None
        self._pipe: _Pipe | None = None
        self._lock = threading.Lock()

    def start(self) -> RenderProcess:
        """Start the child now (it imports and makes its context while the page loads)."""
        with self._lock:
            self._ensure()
        return self

    def _ensure(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            return
        self._close_locked()
        proc = subprocess.Popen([sys.executable, "-m", __name__, str(self.warm_size)],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
        self._proc, self._pipe = proc, _Pipe(proc.stdout, proc.stdin)

    def render(self, job: dict, timeout: float = JOB_TIMEOUT) -> tuple[list[bytes], str]:
        """PNG bytes of each shading of ``job`` and the GL device; :class:`RenderError` else."""
        reply = self.render_reply(job, timeout)
        return reply["png"], reply.get("device", "")

    def render_reply(self, job: dict, timeout: float = JOB_TIMEOUT,
                     while_rendering=None) -> dict:
        """The child's whole reply to ``job`` (module docstring); :class:`RenderError` else.

        ``while_rendering()``, if given, runs in this process while the child draws (its
        exceptions pass through once the reply is read, so the two ends stay in step).
        """
        with self._lock:
            self._ensure()
            failure = None
            try:
                self._pipe.send(job)
                if while_rendering is not None:
                    try:
                        while_rendering()
                    except BaseException as exc:  # re-raised once the reply is read
                        failure = exc
                if not self._pipe.poll(timeout):
                    self._close_locked()
                    raise RenderError(f"the preview renderer did not answer in {timeout:g} s")
                reply = self._pipe.recv()
            except (EOFError, OSError, pickle.UnpicklingError):
                code = self._proc.poll() if self._proc is not None else None
                self._close_locked()
                raise RenderError(
                    f"the preview renderer process exited (code {code}); it restarts on the "
                    "next preview") from None
            if failure is not None:
                raise failure
        if not reply.get("ok"):
            raise RenderError(f"preview: {reply.get('error')}")
        return reply

    def _close_locked(self) -> None:
        proc, pipe = self._proc, self._pipe
        self._proc = self._pipe = None
        if pipe is not None:
            with contextlib.suppress(OSError, ValueError):
                pipe.send(None)
        if proc is not None:
            for stream in (proc.stdin, proc.stdout):
                with contextlib.suppress(OSError):
                    stream.close()
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5.0)

    def close(self) -> None:
        """Stop the child (it releases its GL objects)."""
        with self._lock:
            self._close_locked()


def main() -> None:
    """The child: the protocol on the original stdout; anything else printed goes to stderr."""
    # Ctrl-C at the terminal reaches the whole process group: the parent stops this child by
    # closing its pipe, so the child ignores it (no KeyboardInterrupt traceback of its own).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    out = os.fdopen(os.dup(1), "wb", buffering=0)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    warm = int(sys.argv[1]) if len(sys.argv) > 1 and sys.argv[1].isdigit() else 0
    serve(_Pipe(sys.stdin.buffer, out), warm)


if __name__ == "__main__":
    main()
