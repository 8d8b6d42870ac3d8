"""Optional extras: which ``pip install 'brdf_usd[EXTRA]'`` provides each optional module, and the
one error that names it.

The numeric core (measured files, models, fits, edits, plausibility) needs numpy, scipy and numba
only; USD, the GLSL previews, the editor and Pyblish come with extras, or from
the DCC the package runs in (which ships its own ``pxr``, ``OpenImageIO`` and ``MaterialX``).
"""

from __future__ import annotations

from importlib import import_module
from types import ModuleType

from .errors import BrdfUsdError

#: Top-level module -> the extra that installs it.
EXTRAS = {
    "pxr": "usd",
    "MaterialX": "usd",
    "OpenImageIO": "preview",
    "moderngl": "preview",
    "glcontext": "preview",
    "pyblish": "pipeline",
    "mitsuba": "mitsuba",
    "drjit": "mitsuba",
}


class MissingExtraError(BrdfUsdError, ModuleNotFoundError):
    """An optional module is not installed; the message names the extra that installs it.

    An :class:`ImportError` (so ``except ImportError`` still works) and a
    :class:`~brdf_usd.errors.BrdfUsdError` (so the CLI prints it as one line, exit code 2).
    """

    def __init__(self, extra: str, module: str, what: str = "this"):
        self.extra = extra
        self.module = module
        super().__init__(f"{what} needs the {extra!r} extra: {install_hint(extra)} "
                         f"(No module named {module!r})", name=module)


def install_hint(extra: str) -> str:
    """The pip command that installs ``extra``."""
    return f"pip install 'brdf_usd[{extra}]'"


def require(module: str, extra: str | None = None, what: str = "this") -> ModuleType:
    """Import ``module`` (e.g. ``"pxr.Usd"``), or raise :class:`MissingExtraError` naming
    ``extra`` (by default the one :data:`EXTRAS` maps its top-level package to)."""
    top = module.partition(".")[0]
    try:
        return import_module(module)
    except ModuleNotFoundError as exc:
        if not exc.name or not f"{module}.".startswith(f"{exc.name}."):
            raise  # the module is there; something it imports is not
        raise MissingExtraError(extra or EXTRAS.get(top, top), top, what) from exc


def missing_extra(exc: BaseException, what: str = "this") -> MissingExtraError | None:
    """The :class:`MissingExtraError` that ``exc`` amounts to, or None.

    ``exc`` is a ``ModuleNotFoundError`` of a module in :data:`EXTRAS`, or an error raised while
    handling one (``raise RenderError(...) from None`` after a failed ``import moderngl``).
    """
    for candidate in (exc, exc.__cause__, exc.__context__):
        if isinstance(candidate, MissingExtraError):
            return MissingExtraError(candidate.extra, candidate.module, what)
        if isinstance(candidate, ModuleNotFoundError):
            top = (candidate.name or "").partition(".")[0]
            if top in EXTRAS:
                return MissingExtraError(EXTRAS[top], top, what)
    return None
