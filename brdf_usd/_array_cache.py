"""Constant arrays kept on disk and memory-mapped by later processes (private).

Some arrays are the same in every process of the same code: the MERL bin-centre directions and
weights, a fit's sampling geometry over them, the models' geometry rows over them, the albedo
quadrature's nodes. A fresh process computed them into fresh memory: a one-shot ``usdbrdf fit``
spent about a third of its time there, most of it faulting in zeroed pages. :func:`constant`
computes them once, writes them as ``.npy`` files, and maps them read-only in every later
process: the pages come from the page cache (no arithmetic, no zeroing, one fault per 16 pages),
and processes on one machine share them.

- **Where**: ``$NUMBA_CACHE_DIR/brdf_usd-arrays`` when that is set (a container image's
  ``usdbrdf warm`` fills it with the kernels), else ``$XDG_CACHE_HOME/usdbrdf/arrays``
  (``~/.cache``). One folder per digest of the package's sources and numpy's version, so a
  change of code is a miss; the least recently used of more than :data:`KEEP` such folders are
  removed, and so are a folder's least recently used entries beyond :data:`MAX_BYTES`. Arrays
  under :data:`MIN_BYTES` are computed in every process (cheaper than a file).
- **Written behind**: a new entry is written by a background thread while the process goes
  on (a first use writes a few hundred MB while numba compiles: a third of a second less on 2
  cores); the interpreter waits for it at exit, and :func:`flush` waits for it sooner (the CLI
  does, so that a warning still comes before the command ends).
- **Safe**: an entry is written into a temporary folder and renamed into place (a reader never
  sees half an entry; of two writers, one wins and the other maps its entry). An unreadable or
  misshapen entry is computed again and rewritten, an unwritable cache is bypassed (the arrays
  are computed in memory); each says so once, with one warning line. A result never depends on
  the cache: the arrays are bit for bit what ``build`` returns.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import tempfile
import threading
import weakref
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

log = logging.getLogger("brdf_usd")

#: Digest folders kept (one per version of the code that ran here).
KEEP = 3
#: Arrays smaller than this (bytes, all of a name's together) are not worth a file.
MIN_BYTES = 1 << 20
#: Most bytes a digest folder keeps; beyond it the least recently used entries go.
MAX_BYTES = 1 << 30
_NAME = re.compile(r"[A-Za-z0-9@.=+_-]{1,200}")
_lock = threading.Lock()
_said: set[str] = set()
#: folder -> the arrays a background thread is writing there (this process maps them from memory).
_pending: dict[Path, tuple[np.ndarray, ...]] = {}
_writers: list[threading.Thread] = []
#: id(array) -> (name, weak reference) of every array handed out and still alive.
_names: dict[int, tuple[str, weakref.ref]] = {}
_roots: list[Path] = []


def root() -> Path:
    """This code's folder of the cache (see the module docstring)."""
    if not _roots:
        from ._kernel_cache import source_digest

        explicit = os.environ.get("NUMBA_CACHE_DIR")
        base = (Path(explicit) / "brdf_usd-arrays" if explicit else
                Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "usdbrdf"
                / "arrays")
        _roots.append(base / f"{source_digest()[:16]}-np{np.__version__}")
    return _roots[0]


def constant(name: str, build: Callable[[], tuple[np.ndarray, ...]]) -> tuple[np.ndarray, ...]:
    """The arrays ``build()`` returns, read-only: mapped from the cache, or built and cached.

    Parameters
    ----------
    name : what the arrays are, unique within the package, including every value they depend
        on that is not in the package's sources (letters, digits and ``@.=+_-``).
    build : returns the arrays (numeric or boolean, any shape), which nothing else writes to
        (they are made read-only, and written to the cache behind the caller's back).
    """
    if not _NAME.fullmatch(name):
        raise ValueError(f"array cache name {name!r}")
    folder = root() / name
    with _lock:
        arrays = _pending.get(folder)
    if arrays is None:
        arrays = _read(folder)
    if arrays is None:
        arrays = read_only(tuple(np.asarray(a) for a in build()))
        if sum(a.nbytes for a in arrays) >= MIN_BYTES:
            _write_behind(folder, arrays)
    with _lock:  # (read-only in every case: mapped, pending or just built)
        for k, a in enumerate(arrays):
            _names[id(a)] = (f"{name}.{k}", weakref.ref(a, partial(_forget, id(a))))
    return arrays


def derived(prefix: str, inputs: tuple, build: Callable[[], tuple[np.ndarray, ...]],
            keep: bool = True) -> tuple[np.ndarray, ...]:
    """The arrays ``build()`` makes from ``inputs``, read-only: a :func:`constant` named after
    ``prefix`` and the inputs' names where every input is one (and ``keep``), else built in
    this process."""
    names = [name_of(a) for a in inputs]
    if keep and all(names):
        return constant(f"{prefix}@{'+'.join(names)}", build)
    return read_only(build())


def read_only(arrays: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """``arrays``, each made read-only (the same objects)."""
    for a in arrays:
        a.flags.writeable = False
    return arrays


def _forget(key: int, _ref) -> None:
    _names.pop(key, None)


def name_of(array) -> str | None:
    """The cache name of an array :func:`constant` returned (to name constants derived from
    it), else None."""
    hit = _names.get(id(array))
    return hit[0] if hit is not None and hit[1]() is array else None


def _read(folder: Path) -> tuple[np.ndarray, ...] | None:
    try:
        files = sorted(folder.glob("*.npy"), key=lambda p: int(p.stem))
    except (OSError, ValueError):
        files = []
    if not files:
        return None
    try:
        if [int(p.stem) for p in files] != list(range(len(files))):
            raise ValueError("missing arrays")
        # np.asarray: plain read-only ndarrays sharing the mapping (not np.memmap instances)
        arrays = tuple(np.asarray(np.load(p, mmap_mode="r", allow_pickle=False)) for p in files)
    except (OSError, ValueError, EOFError) as exc:
        reason = (str(exc).splitlines() or [type(exc).__name__])[0]
        _warn_once("corrupt", f"array cache entry {folder} is unreadable ({reason}); computing "
                   "it again")
        shutil.rmtree(folder, ignore_errors=True)
        return None
    try:
        os.utime(folder)  # recently used (see _evict)
    except OSError:
        pass
    return arrays


def _write_behind(folder: Path, arrays: tuple[np.ndarray, ...]) -> None:
    """:func:`_write` on a thread of its own (not a daemon: the interpreter waits for it)."""

    def run() -> None:
        try:
            _write(folder, arrays)
        finally:
            with _lock:
                _pending.pop(folder, None)

    with _lock:
        _pending[folder] = arrays
        _writers[:] = [t for t in _writers if t.is_alive()]
        writer = threading.Thread(target=run, name="brdf_usd-array-cache")
        _writers.append(writer)
    writer.start()


def flush() -> None:
    """Wait until every entry this process is writing is in place (or given up, with its
    warning)."""
    while True:
        with _lock:
            writers = [t for t in _writers if t.is_alive()]
            _writers[:] = writers
        if not writers:
            return
        for t in writers:
            t.join()


def _write(folder: Path, arrays: tuple[np.ndarray, ...]) -> None:
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        new = not any(folder.parent.iterdir())
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    except OSError as exc:
        _warn_once("unwritable", f"array cache {folder.parent} is not writable "
                   f"({exc.strerror or exc}); constant arrays are computed in every process")
        return
    try:
        for k, a in enumerate(arrays):
            np.save(tmp / f"{k}.npy", a, allow_pickle=False)
    except OSError as exc:  # a full disk, a file size limit
        shutil.rmtree(tmp, ignore_errors=True)
        _warn_once("unwritable", f"array cache {folder.parent} could not be written "
                   f"({exc.strerror or exc}); constant arrays are computed in every process")
        return
    try:
        os.rename(tmp, folder)  # atomic; fails where another process was first
    except OSError:
        pass
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if new:
        _prune(folder.parent)
    _evict(folder.parent)


def _prune(current: Path) -> None:
    """Remove the least recently written digest folders beyond :data:`KEEP`."""
    try:
        others = [p for p in current.parent.iterdir() if p.is_dir() and p != current]
        others.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for old in others[KEEP - 1:]:
        shutil.rmtree(old, ignore_errors=True)


def _evict(digest: Path) -> None:
    """Remove the least recently used entries of ``digest`` beyond :data:`MAX_BYTES`."""
    try:
        entries = [(p.stat().st_mtime, sum(f.stat().st_size for f in p.iterdir()), p)
                   for p in digest.iterdir() if p.is_dir() and not p.name.startswith(".")]
    except OSError:
        return
    total = sum(size for _, size, _ in entries)
    for _, size, path in sorted(entries):
        if total <= MAX_BYTES:
            break
        shutil.rmtree(path, ignore_errors=True)
        total -= size


def _warn_once(kind: str, text: str) -> None:
    if kind not in _said:
        _said.add(kind)
        log.warning("%s", text)
