"""Filling the material library (the USD stage of :mod:`brdf_usd.usd.library`): a build from
folders of measured files on an executor (``usdbrdf db build``) and adding named files
(``usdbrdf db add``), both incremental by SHA-256.

A build (:func:`build_library`) finds measured files under folders by their content (MERL
``.binary``, RGL ``.bsdf``: the formats' ``sniff``), fits only new or changed files (by
SHA-256; an unchanged stat spares re-hashing), drops entries whose file is gone, and rewrites
the library atomically. It holds the library's lock (:func:`brdf_usd.usd.library.library_lock`)
for its whole run, so two builders at once run one after the other: the second finds the
first's fits and fits only what is still missing.

An add (:func:`add_files`) fits its files in this process outside the lock (parallel adds fit
in parallel), then takes the lock, re-reads the library and writes only its own entries, so two
``usdbrdf db add`` at once both keep their materials.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import BrdfUsdError, DatabaseError, ParameterValueError, choices
from ..usd.library import (
    Library,
    LibraryEntry,
    Update,
    check_library_path,
    check_name,
    library_lock,
    unique_name,
    write_library,
)


@dataclass
class BuildReport:
    """What a build or an add did: materials fitted, kept, dropped; per-material fit seconds."""

    library: str
    fitted: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    wall: float = 0.0

    def to_dict(self) -> dict:
        return {"library": self.library, "fitted": self.fitted, "reused": self.reused,
                "removed": self.removed, "seconds": self.seconds, "wall": self.wall}


def find_measured(folders: Iterable[str | os.PathLike]) -> list[tuple[Path, str]]:
    """``[(path, format), ...]`` of every regular file under ``folders`` whose content is a
    measured BRDF (the formats' ``sniff`` of its first bytes), sorted, resolved, unique."""
    from ..measured import FORMATS

    found: dict[Path, str] = {}
    for folder in folders:
        folder = Path(folder)
        if not folder.is_dir():
            raise DatabaseError(f"{folder}: not a folder of measured files")
        for root, dirs, files in os.walk(folder):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            for name in sorted(files):
                p = Path(root, name)
                if name.startswith(".") or not p.is_file():
                    continue
                try:
                    with open(p, "rb") as f:
                        head = f.read(64)
                except OSError:
                    continue
                fmt = next((n for n, c in FORMATS.items() if c.sniff(head)), None)
                if fmt is not None:
                    found.setdefault(p.resolve(), fmt)
    return sorted(found.items())


def _check_fits(models: Sequence[str], metric: str) -> list[str]:
    from ..fit import METRICS
    from ..usd import author as A

    models = list(dict.fromkeys(models)) or ["ggx"]
    A.check_models(models, "--model")
    if metric not in METRICS:
        raise DatabaseError(f"unknown metric {metric!r}; valid metrics: {choices(METRICS)}")
    return models


def _missing(e: LibraryEntry | None, path: Path, models: list[str], metric: str) -> list[str]:
    """The models ``path`` must be fitted for, given its entry ``e`` (None: every one): those
    the entry lacks for ``metric`` on the file's content; all it has too once that changed (or
    once the entry is given another file)."""
    from ..usd.stage import measured_sha256

    if e is None:
        return list(models)
    if e.file is None or e.file.resolve() != path:
        return sorted({*models, *e.fits})
    sha = measured_sha256(path, (e.stat, e.sha256) if e.stat else None)
    want = models if sha == e.sha256 else sorted({*models, *e.fits})
    return [m for m in want if sha != e.sha256 or m not in e.fits
            or e.fits[m].metric != metric or e.fits[m].sha256 != sha]


def _update(name: str, r: dict) -> Update:
    from ..fit import Fit

    return Update(name, Path(r["path"]), r["format"], r["sha256"],
                  [Fit.from_dict(d) for d in r["fits"].values()])


def build_library(folders: Sequence[str | os.PathLike], output: str | os.PathLike,
                  models: Sequence[str] = ("ggx",), metric: str = "log", *,
                  workers: int | None = None, dask: str | None = None,
                  bar: bool | None = None) -> BuildReport:
    """Build or update the library ``output`` from the measured files under ``folders``.

    Parameters
    ----------
    folders : folders searched (recursively) for measured files, by content.
    output : the library stage (``.usda``); created, or updated in place (atomically).
    models, metric : fits to make (each file gets every model).
    workers : processes of the default :class:`~concurrent.futures.ProcessPoolExecutor`.
    dask : address of a Dask distributed scheduler to fit on instead (same file paths there).
    bar : progress bar on/off (None: :mod:`brdf_usd._progress`'s switch).

    Returns
    -------
    :class:`BuildReport`. Only files that are new, changed (by SHA-256) or lack a model's fit
    are fitted; entries whose file no longer exists are dropped (``removed``).
    """
    from ..files import refuse_overwrite

    t0 = time.perf_counter()
    models = _check_fits(models, metric)
    output = check_library_path(output)  # not a library: refused before any work
    files = find_measured(folders)
    refuse_overwrite(output, [path for path, _ in files])  # (path, format) pairs
    report = BuildReport(str(output))
    with library_lock(output):
        old = Library.open(output) if output.exists() else Library(output, {})
        by_file = {e.file.resolve(): e for e in old.entries.values()
                   if e.file is not None and e.file.is_file()}
        report.removed = sorted(n for n, e in old.entries.items()
                                if e.file is None or not e.file.is_file())
        todo: list[tuple[Path, list[str]]] = []
        for path, _ in files:
            missing = _missing(by_file.get(path), path, models, metric)
            if missing:
                todo.append((path, missing))
            else:
                report.reused.append(by_file[path].name)
        results = _fit_all(todo, metric, workers, dask, bar)
        if results or report.removed or not output.exists():  # else left as it is
            taken = set(old.entries) - set(report.removed)
            updates = []
            for r in results:
                e = by_file.get(Path(r["path"]))
                name = e.name if e is not None else unique_name(
                    Path(r["path"]).name.split(".")[0], taken)
                updates.append(_update(name, r))
                report.fitted.append(name)
                report.seconds[name] = float(r["seconds"])
            write_library(output, report.removed, updates)
    report.wall = time.perf_counter() - t0
    return report


def _fit_all(todo, metric, workers, dask, bar) -> list[dict]:
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    from .._progress import progress
    from .worker import executor, fit_file

    if not todo:
        return []
    out = []
    with executor(workers=workers, dask=dask) as pool:
        futures = {pool.submit(fit_file, str(p), list(ms), metric): p for p, ms in todo}
        for fut in progress(as_completed(futures), total=len(futures), desc="fitting",
                            enabled=bar):
            try:
                out.append(fut.result())
            except BrokenProcessPool:
                raise DatabaseError(f"{futures[fut]}: the worker fitting it died (out of "
                                    "memory?); nothing was written") from None
            except BrdfUsdError:
                raise
            except Exception as exc:  # e.g. a Dask worker without brdf_usd or the file
                raise DatabaseError(f"{futures[fut]}: fitting failed on the worker "
                                    f"({type(exc).__name__}: {exc}); nothing was written") \
                    from None
    return sorted(out, key=lambda r: r["path"])


# -- adding named files ----------------------------------------------------------------------


def _entry_for(lib: Library, path: Path, name: str | None) -> LibraryEntry | None:
    """The entry an added file updates: ``name``'s, else the one of the same file (None: a new
    material); a file that already is another material than ``name`` is refused."""
    same = [e for e in lib.entries.values() if e.file is not None and e.file.resolve() == path]
    if name is None:
        return same[0] if same else None
    other = [e.name for e in same if e.name != name]
    if other:
        raise ParameterValueError(f"{path}: is already library material {other[0]!r} of "
                                  f"{lib.path}; give --name {other[0]} or no --name")
    return lib.entries.get(name)


def add_files(library: str | os.PathLike, files: Sequence[str | os.PathLike],
              models: Sequence[str] = ("ggx",), metric: str = "log",
              names: Sequence[str] | None = None, *,
              bar: bool | None = None) -> tuple[list[str], BuildReport]:
    """Add (or update) measured files in the library ``library`` (created if absent), fitting
    each in this process (module docstring).

    Parameters
    ----------
    library : the library stage (``.usda``).
    files : measured files; the library references each where it lies.
    models, metric : the fits each gets; fits made on the file's current content (by SHA-256)
        are kept.
    names : a material name per file (default: made from the file's name, ``gold-paint`` ->
        ``gold_paint``; a file already in the library keeps its name). A name that exists is
        updated to its file.

    Returns
    -------
    The material name of each file, in order, and the :class:`BuildReport` (``fitted``,
    ``reused``). Every file is read and fitted before the library changes: a bad one leaves it
    as it was.
    """
    from .._progress import progress
    from ..files import refuse_overwrite
    from .worker import fit_measured

    t0 = time.perf_counter()
    models = _check_fits(models, metric)
    library = check_library_path(library)
    if names is not None and len(names) != len(files):
        raise ParameterValueError(f"--name given {len(names)} times for {len(files)} files; "
                                  "give one per file or none")
    names = [check_name(n) for n in names] if names is not None else [None] * len(files)
    if len(set(n for n in names if n)) < len([n for n in names if n]):
        raise ParameterValueError(f"--name: each file needs a name of its own, got "
                                  f"{choices(names)}")
    paths = []
    for f in files:
        p = Path(f)
        if not p.is_file():
            raise DatabaseError(f"{p}: no such measured file")
        paths.append(p.resolve())
    refuse_overwrite(library, paths)
    old = Library.open(library) if library.exists() else Library(library, {})
    results: list[dict | None] = []
    for path, name in zip(progress(paths, total=len(paths), desc="fitting", enabled=bar),
                          names, strict=True):
        missing = _missing(_entry_for(old, path, name), path, models, metric)
        results.append(fit_measured(str(path), missing, metric) if missing else None)
    report = BuildReport(str(library))
    added = []
    with library_lock(library):  # the library as it is now, so others' entries are kept
        now = Library.open(library) if library.exists() else Library(library, {})
        taken = set(now.entries)
        updates = []
        for path, name, r in zip(paths, names, results, strict=True):
            e = _entry_for(now, path, name)
            if r is None and e is not None and not _missing(e, path, models, metric):
                report.reused.append(e.name)
                added.append(e.name)
                continue
            if r is None:  # changed by another writer meanwhile: fit it now
                r = fit_measured(str(path), _missing(e, path, models, metric),
                                 metric)
            key = name or (e.name if e is not None else unique_name(path.name.split(".")[0],
                                                                    taken))
            taken.add(key)
            updates.append(_update(key, r))
            report.fitted.append(key)
            report.seconds[key] = float(r["seconds"])
            added.append(key)
        if updates or not library.exists():
            write_library(library, (), updates)
    report.wall = time.perf_counter() - t0
    return added, report
