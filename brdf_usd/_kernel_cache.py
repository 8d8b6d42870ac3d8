"""numba's kernel cache, made safe for a pipeline (private; applied when numba first loads).

numba caches compiled kernels on disk (``cache=True``) and trusts what it finds there:

- an entry is fresh while *its own* source file is unchanged, but our kernels inline and call
  functions of other modules (the transfer formulas, the models' terms): after a change there,
  numba ran the old compiled code, a wrong result with no warning;
- a corrupt index or data file (a disk filled mid-write, two hosts sharing a cache folder)
  raises a pickle error from deep inside numba;
- a package whose folder and cache folders are all read-only raises ``RuntimeError: cannot
  cache function`` when a kernel module is imported.

:func:`harden` stamps every entry of the package's kernels with a digest of all its kernel
sources (every module that uses numba), so a change anywhere among them is a miss, and makes a
corrupt or unwritable cache a miss too: the kernel is compiled (and the entry rewritten where
the folder is writable), and one warning line says what happened (``usdbrdf: warning: ...``).
A result never depends on the cache: it only skips compiling.
"""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger("brdf_usd")
_said: set[str] = set()


def _warn_once(kind: str, text: str) -> None:
    if kind not in _said:
        _said.add(kind)
        log.warning("%s", text)


def kernel_digest() -> str:
    """sha256 of the sources of every module of the package that uses numba (cached)."""
    return _digests()[0]


def source_digest() -> str:
    """sha256 of the sources of every module of the package (cached; the array cache's key)."""
    return _digests()[1]


def _digests() -> tuple[str, str]:
    if not _digest:
        import hashlib

        kernels, every = hashlib.sha256(), hashlib.sha256()
        root = Path(__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            text = path.read_bytes()
            entry = str(path.relative_to(root)).encode() + b"\0" + text
            every.update(entry)
            if b"numba" in text:
                kernels.update(entry)
        _digest.append((kernels.hexdigest(), every.hexdigest()))
    return _digest[0]


_digest: list[tuple[str, str]] = []


def harden() -> None:
    """Patch numba's cache (idempotent): the package's entries are stale when any of its kernel
    sources changed, corrupt entries are misses, an unwritable cache compiles in memory (each
    of the last two says so once)."""
    from numba.core import caching, dispatcher

    if getattr(caching, "_brdf_usd_hardened", False):
        return
    caching._brdf_usd_hardened = True
    mixin = caching._SourceFileBackedLocatorMixin
    source_stamp = mixin.get_source_stamp
    package = str(Path(__file__).resolve().parent)

    def get_source_stamp(self):
        stamp = source_stamp(self)
        if str(self._py_file).startswith(package):  # ours: stale when any kernel source changed
            return (stamp, kernel_digest())
        return stamp

    mixin.get_source_stamp = get_source_stamp
    index_file = caching.IndexDataCacheFile
    load_index, load_data = index_file._load_index, index_file._load_data

    def _load_index(self):
        try:
            return load_index(self)
        except Exception as exc:  # a corrupt index: a miss, rewritten on save
            _warn_once("corrupt", f"kernel cache entry {self._index_path} is unreadable "
                       f"({type(exc).__name__}); compiling it again")
            return {}

    def _load_data(self, name):
        try:
            return load_data(self, name)
        except OSError:
            raise
        except Exception as exc:  # numba treats OSError as a missing data file: a miss
            _warn_once("corrupt", f"kernel cache entry {self._data_path(name)} is unreadable "
                       f"({type(exc).__name__}); compiling it again")
            raise OSError(str(exc)) from exc

    index_file._load_index, index_file._load_data = _load_index, _load_data

    save_overload = caching.Cache.save_overload

    def _save_overload(self, sig, data):
        try:
            return save_overload(self, sig, data)
        except OSError as exc:  # a cache folder that became unwritable: keep it in memory
            _warn_once("unwritable", f"kernel cache {self._cache_path} is not writable "
                       f"({exc.strerror or exc}); kernels stay compiled for this process only "
                       "(set NUMBA_CACHE_DIR to a writable folder, or run usdbrdf warm)")

    caching.Cache.save_overload = _save_overload

    enable_caching = dispatcher.Dispatcher.enable_caching

    def _enable_caching(self):
        try:
            enable_caching(self)
        except RuntimeError as exc:  # no writable cache location at all
            if "cannot cache" not in str(exc):
                raise
            _warn_once("unwritable", "no writable kernel cache for the package (its folder "
                       "and the user's cache are read-only); kernels are compiled for this "
                       "process only (set NUMBA_CACHE_DIR to a writable folder, or run usdbrdf "
                       "warm where one is)")

    dispatcher.Dispatcher.enable_caching = _enable_caching
