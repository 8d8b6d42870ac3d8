"""Run set-up when a package first loads, instead of loading it to set up (private).

``import brdf_usd`` must register the ``usdBrdf`` schemas before anything builds USD's schema
registry, the CLI must catch USD's diagnostics, and numba's kernel cache is hardened against
corrupt or unwritable folders; all of it used to need ``pxr`` or ``numba`` loaded up front, which
cost every process a third of a second, also those that never open a stage (``usdbrdf fit
FILE``, ``--help``). :func:`when_imported` runs a callback at once where the package is loaded,
and otherwise right after its first (outermost) import completes, before the importer can use
it: the schemas are then registered before any schema registry exists. Nothing is loaded and no
environment variable is set (child processes see none of it).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable

_callbacks: dict[str, list[Callable[[], None]]] = {}
_lock = threading.RLock()
_depth: dict[str, int] = {}


def loaded(package: str) -> bool:
    """True when ``package`` (a top-level name) or one of its modules is imported."""
    prefix = package + "."
    return any(name == package or name.startswith(prefix) for name in list(sys.modules))


def when_imported(package: str, callback: Callable[[], None]) -> None:
    """Call ``callback()`` now if ``package`` is loaded, else once its first import ends."""
    with _lock:
        if loaded(package) and not _depth.get(package):
            callback()
            return
        _callbacks.setdefault(package, []).append(callback)
        if not any(isinstance(f, _Finder) for f in sys.meta_path):
            sys.meta_path.insert(0, _Finder())


def cancel(package: str, callback: Callable[[], None]) -> None:
    """Forget a callback of :func:`when_imported` that has not run yet."""
    with _lock:
        waiting = _callbacks.get(package, [])
        waiting[:] = [c for c in waiting if c is not callback]
        if not waiting:
            _callbacks.pop(package, None)
        _uninstall_if_idle()


def _uninstall_if_idle() -> None:
    if not _callbacks:
        sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _Finder)]


def _fire(package: str) -> None:
    with _lock:
        pending = _callbacks.pop(package, [])
        _uninstall_if_idle()
    for callback in pending:
        callback()


class _Finder:
    """A meta path finder (importlib's protocol) that finds nothing itself: it wraps the
    loader of the watched packages' modules so that the callbacks run when the outermost one
    (a submodule for ``pxr``, whose bare package is empty) has executed."""

    def find_spec(self, name, path, target=None):
        package = name.partition(".")[0]
        if package not in _callbacks:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None:
                break
        else:
            return None
        execute = getattr(spec.loader, "exec_module", None)
        if execute is None:
            return spec

        def exec_module(module, _execute=execute):
            with _lock:
                _depth[package] = _depth.get(package, 0) + 1
            try:
                _execute(module)
            finally:
                with _lock:
                    _depth[package] -= 1
                    done = _depth[package] == 0
            # pxr's package alone is empty: wait for a module of it (pxr.Tf comes first)
            if done and (name != package or package != "pxr"):
                _fire(package)

        spec.loader.exec_module = exec_module
        return spec
