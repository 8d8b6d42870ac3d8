"""Run set-up when USD's Python modules load, instead of loading them to set up.

``import brdf_usd`` must register the ``usdBrdf`` schemas before anything builds USD's schema
registry, and the CLI must catch USD's diagnostics; both used to import ``pxr`` up front, which
cost every process a third of a second, also those that never open a stage (``usdbrdf fit
FILE``, ``--help``). :func:`when_loaded` runs a callback at once where ``pxr`` is loaded, and
otherwise right after the first (outermost) import of a ``pxr`` module completes, before the
importer can use it: the schemas are then registered before any schema registry exists.
Nothing is loaded and no environment variable is set (child processes see none of it).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable

_callbacks: list[Callable[[], None]] = []
_lock = threading.RLock()
_depth = [0]


def loaded() -> bool:
    """True when a ``pxr`` module has been imported in this process."""
    return any(name == "pxr" or name.startswith("pxr.") for name in list(sys.modules))


def when_loaded(callback: Callable[[], None]) -> None:
    """Call ``callback()`` now if ``pxr`` is loaded, else once the first ``pxr`` import ends."""
    with _lock:
        if loaded() and _depth[0] == 0:
            callback()
            return
        _callbacks.append(callback)
        if not any(isinstance(f, _Finder) for f in sys.meta_path):
            sys.meta_path.insert(0, _Finder())


def cancel(callback: Callable[[], None]) -> None:
    """Forget a callback of :func:`when_loaded` that has not run yet."""
    with _lock:
        _callbacks[:] = [c for c in _callbacks if c is not callback]
        if not _callbacks:
            sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _Finder)]


def _fire() -> None:
    with _lock:
        sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _Finder)]
        pending, _callbacks[:] = list(_callbacks), []
    for callback in pending:
        callback()


class _Finder:
    """A meta path finder (importlib's protocol) that finds nothing itself: it wraps the
    loader of ``pxr`` modules so that the callbacks run when the outermost one has executed."""

    def find_spec(self, name, path, target=None):
        if name != "pxr" and not name.startswith("pxr."):
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None:
                break
        else:
            return None
        loader = spec.loader
        execute = getattr(loader, "exec_module", None)
        if execute is None:
            return spec

        def exec_module(module, _execute=execute):
            _depth[0] += 1
            try:
                _execute(module)
            finally:
                _depth[0] -= 1
            if _depth[0] == 0 and name != "pxr":
                _fire()

        loader.exec_module = exec_module
        return spec
