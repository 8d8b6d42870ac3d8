"""The process's one headless OpenGL context: a standalone EGL context, created lazily, reused.

On CPU-only machines Mesa's llvmpipe renders; where a GPU and its EGL driver exist, they do.
Without a usable EGL the error says what is missing and how to install it; nothing else in the
package needs a context, so everything that does not render keeps working.
"""

from __future__ import annotations

import ctypes.util
import threading

from ..errors import RenderError

#: The packages that provide EGL + Mesa's drivers on Debian/Ubuntu.
INSTALL_HINT = (
    "install EGL and Mesa's drivers (Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 "
    "libgl1-mesa-dri), or a GPU driver that provides libEGL"
)
#: Lowest OpenGL version the shaders need (texelFetch, integer maths, float render targets).
REQUIRED_VERSION = 330

_lock = threading.Lock()
_context = None
_failure: str | None = None


def get_context():
    """The shared standalone EGL ``moderngl.Context``, created on first use.

    Raises
    ------
    RenderError
        When moderngl, libEGL or an EGL device is missing, or OpenGL is older than 3.3; the
        message says which and how to install what is missing. The failure is remembered, so
        later calls fail fast with the same message.
    """
    global _context, _failure
    with _lock:
        if _context is not None:
            return _context
        if _failure is not None:
            raise RenderError(_failure)
        try:
            _context = _create()
        except RenderError as exc:
            _failure = str(exc)
            raise
        return _context


def _create():
    try:
        import moderngl
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise RenderError(f"moderngl is not installed ({exc}); pip install moderngl") from None
    if ctypes.util.find_library("EGL") is None and not _loadable("libEGL.so.1"):
        raise RenderError(f"cannot render previews: libEGL is not installed; {INSTALL_HINT}")
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=REQUIRED_VERSION)
    except Exception as exc:  # moderngl/glcontext raise plain Exceptions with the EGL reason
        raise RenderError(
            f"cannot render previews: no usable EGL device or driver ({exc}); {INSTALL_HINT}"
        ) from None
    if ctx.version_code < REQUIRED_VERSION:
        found = ctx.info.get("GL_VERSION", ctx.version_code)
        ctx.release()
        raise RenderError(
            f"cannot render previews: OpenGL {found} found, {REQUIRED_VERSION // 100}."
            f"{REQUIRED_VERSION % 100 // 10} or later is needed; {INSTALL_HINT}"
        )
    return ctx


def _loadable(name: str) -> bool:
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def egl_status() -> tuple[bool, str]:
    """(True, renderer) when a context can be made, else (False, why); never raises."""
    try:
        ctx = get_context()
    except RenderError as exc:
        return False, str(exc)
    return True, device_name(ctx)


def device_name(ctx=None) -> str:
    """``GL_RENDERER`` of the context, e.g. ``llvmpipe (LLVM 15.0.6, 256 bits)``."""
    ctx = ctx or get_context()
    return str(ctx.info.get("GL_RENDERER", "unknown"))


def check_errors(ctx=None, where: str = "") -> None:
    """Raise :class:`RenderError` if the context holds an OpenGL error."""
    ctx = ctx or get_context()
    err = ctx.error
    if err != "GL_NO_ERROR":
        raise RenderError(f"OpenGL error {err}" + (f" after {where}" if where else ""))


def park(ctx=None) -> None:
    """Bind a 1x1 framebuffer kept for the context's life.

    Call before releasing the bound framebuffer: moderngl restores the previous binding when it
    creates the next framebuffer, and a deleted one there raises GL_INVALID_OPERATION.
    """
    ctx = ctx or get_context()
    extra = ctx.extra if isinstance(ctx.extra, dict) else {}
    fbo = extra.get("brdf_usd_park")
    if fbo is None:
        tex = ctx.texture((1, 1), 4)
        fbo = extra["brdf_usd_park"] = ctx.framebuffer(color_attachments=[tex])
        ctx.extra = extra
    fbo.use()
