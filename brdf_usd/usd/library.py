"""The material library as a USD stage: one Material per measured file, with ``MeasuredBrdfAPI``
and its fits authored exactly as on any asset, built incrementally on an executor.

Layout of ``library.usda``::

    /Library                      Scope, customData usdbrdf:library = {version: 1}
    /Library/<name>               Material, MeasuredBrdfAPI (file relative to the library),
                                  brdf:measured:sha256, BrdfFitAPI:<model> per fitted model

A build (:func:`build_library`) finds measured files under folders by their content (MERL
``.binary``, RGL ``.bsdf``: the formats' ``sniff``), fits only new or changed files (by
SHA-256; an unchanged stat spares re-hashing), drops entries whose file is gone, and rewrites
the library atomically. The whole build holds an exclusive lock
(:func:`brdf_usd.files.exclusive_lock`) on ``.<library>.lock`` beside it, so two builders at
once run one after the other: the second finds the first's fits and fits only what is still
missing. Tables are never held by the library: an entry loads its
table on demand (:meth:`LibraryEntry.load`), checked against the hash its fits were made on.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from ..errors import (
    BrdfUsdError,
    DatabaseError,
    HashMismatchError,
    OutputError,
    StageError,
    choices,
)
from ..files import refuse_overwrite
from . import author as A
from .stage import MeasuredMaterial, file_stat, find_materials, measured_sha256

#: Version of the library layout (``customData["usdbrdf"]["library"]["version"]`` on the root).
LIBRARY_VERSION = 1
ROOT = "/Library"
_MARKER = "usdbrdf:library"


def lock_path(library: str | os.PathLike) -> Path:
    """The lock file of a library: ``.<name>.lock`` beside it."""
    p = Path(library)
    return p.with_name(f".{p.name}.lock")


@contextlib.contextmanager
def library_lock(library: str | os.PathLike) -> Iterator[None]:
    """Hold the exclusive lock of a library (blocking until other builders let it go)."""
    from ..files import exclusive_lock

    with exclusive_lock(lock_path(library), what="library lock"):
        yield


# -- reading -----------------------------------------------------------------------------------


@dataclass
class LibraryEntry:
    """One material of a library: its file, hash and fits (never its table)."""

    name: str
    file: Path | None
    asset: str
    format: str
    sha256: str
    fits: dict[str, A.StageFit]
    stat: list[int] = field(default_factory=list)

    def fit(self, model: str) -> A.StageFit:
        """The fit of ``model``; :class:`DatabaseError` naming the fitted models otherwise."""
        f = self.fits.get(model)
        if f is None:
            raise DatabaseError(f"library material {self.name!r} has no {model!r} fit (fits: "
                                f"{choices(self.fits)}); rebuild with `usdbrdf db build "
                                f"--model {model}`")
        return f

    def check(self) -> Path:
        """The file, checked to be the content the fits were made on (:class:`DatabaseError`
        when missing, :class:`HashMismatchError` when changed)."""
        if self.file is None or not self.file.is_file():
            raise DatabaseError(f"library material {self.name!r}: its file {self.asset!r} is "
                                "missing; rebuild the library with `usdbrdf db build`")
        sha = measured_sha256(self.file, (self.stat, self.sha256) if self.stat else None)
        if sha != self.sha256:
            raise HashMismatchError(
                f"library material {self.name!r}: {self.file} changed since its fit (sha256 "
                f"{sha[:12]}, fitted on {self.sha256[:12]}); rebuild the library with "
                "`usdbrdf db build` to refit it")
        return self.file

    def load(self):
        """The measured table, checked against the hash of the fits (:meth:`check`)."""
        from ..measured import load

        return load(self.check())


def _entry(m: MeasuredMaterial) -> LibraryEntry:
    info = m.prim.GetCustomDataByKey("usdbrdf:measured")
    stat = list(info.get("stat") or []) if isinstance(info, dict) else []
    return LibraryEntry(name=m.name, file=m.file, asset=m.asset, format=m.format,
                        sha256=m.recorded_sha256, fits=A.read_fits(m.prim), stat=stat)


class Library:
    """A library stage, read once: its entries by name and their nearest-neighbour indexes."""

    def __init__(self, path: Path, entries: dict[str, LibraryEntry]):
        self.path = path
        self.entries = entries
        self._indexes: dict[str, object] = {}

    @classmethod
    def open(cls, path: str | os.PathLike) -> Library:
        """Read a library; :class:`DatabaseError` when ``path`` is not one."""
        path = Path(path)
        if not path.is_file():
            raise DatabaseError(f"{path}: no such library; build one with `usdbrdf db build`")
        stage = _open_library_stage(path)
        root = stage.GetPrimAtPath(ROOT)
        info = root.GetCustomDataByKey(_MARKER) if root else None
        if not isinstance(info, dict) or info.get("version") != LIBRARY_VERSION:
            raise DatabaseError(f"{path}: not a material library (no {ROOT} prim made by "
                                "`usdbrdf db build`)")
        entries = {m.name: _entry(m) for m in find_materials(stage)
                   if str(m.prim.GetPath().GetParentPath()) == ROOT}
        return cls(path, entries)

    @property
    def names(self) -> list[str]:
        return sorted(self.entries)

    def __len__(self) -> int:
        return len(self.entries)

    def entry(self, name: str) -> LibraryEntry:
        """The entry ``name``: a material's name (``gold_metallic_paint``) or the stem of its
        file (``gold-metallic-paint``, which names are made from); the error lists the
        library's materials."""
        if name in self.entries:
            return self.entries[name]
        by_stem = [e.name for e in self.entries.values()
                   if PurePosixPath(e.asset).stem == name
                   or (e.file is not None and e.file.stem == name)]
        if len(by_stem) == 1:
            return self.entries[by_stem[0]]
        if by_stem:
            raise DatabaseError(f"{self.path}: {name!r} is the file stem of several materials: "
                                f"{choices(by_stem)}; give one of those names")
        raise DatabaseError(f"{self.path}: no material {name!r} (by name or file stem); "
                            f"library materials: {choices(self.names)}")

    def index(self, model: str = "ggx", formats: Sequence[str] | None = None):
        """The :class:`~brdf_usd.models.space.ParameterIndex` of the ``model`` fits (of the
        entries of ``formats``, default all), built once per library load."""
        from ..models.space import ParameterIndex

        key = (model, tuple(formats) if formats else None)
        if key not in self._indexes:
            items = [(n, e.fits[model].params) for n, e in sorted(self.entries.items())
                     if model in e.fits and (not formats or e.format in formats)]
            if not items:
                raise DatabaseError(f"{self.path}: no {model!r} fits"
                                    + (f" of {choices(formats)} files" if formats else "")
                                    + f"; build with `usdbrdf db build --model {model}`")
            self._indexes[key] = ParameterIndex(model, items)
        return self._indexes[key]

    def nearest(self, model: str, params: Mapping, k: int = 2, base: Mapping | None = None,
                formats: Sequence[str] | None = None) -> list[tuple[str, float]]:
        """The ``k`` entries whose fits are nearest to ``params`` (the others from ``base``,
        else the library median: :class:`~brdf_usd.models.space.ParameterIndex`)."""
        return self.index(model, formats).query(params, k=k, base=base)


def _open_library_stage(path: Path):
    try:
        from .stage import open_stage

        return open_stage(path)
    except StageError as exc:
        raise DatabaseError(f"{path}: not a material library ({str(exc).split(': ', 1)[-1]})") \
            from None


# -- finding measured files ------------------------------------------------------------------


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


# -- building ----------------------------------------------------------------------------------


@dataclass
class BuildReport:
    """What a build did: materials fitted, kept, dropped; per-material fit seconds."""

    library: str
    fitted: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    wall: float = 0.0

    def to_dict(self) -> dict:
        return {"library": self.library, "fitted": self.fitted, "reused": self.reused,
                "removed": self.removed, "seconds": self.seconds, "wall": self.wall}


def _asset(library: Path, file: Path) -> str:
    rel = os.path.relpath(file, library.resolve().parent)
    return Path(rel).as_posix() if rel.startswith("..") else "./" + Path(rel).as_posix()


def _unique_name(stem: str, taken: set[str]) -> str:
    from pxr import Tf

    base = Tf.MakeValidIdentifier(stem)
    name, i = base, 2
    while name in taken:
        name, i = f"{base}_{i}", i + 1
    taken.add(name)
    return name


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
    from .._progress import progress
    from ..fit import METRICS

    t0 = time.perf_counter()
    output = Path(output)
    models = list(dict.fromkeys(models)) or ["ggx"]
    A.check_models(models, "--model")
    if metric not in METRICS:
        raise DatabaseError(f"unknown metric {metric!r}; valid metrics: {choices(METRICS)}")
    if output.suffix.lower() not in (".usda", ".usd", ".usdc"):
        raise OutputError(f"{output}: the library is a USD stage; name it *.usda")
    if not output.parent.resolve().is_dir():
        raise OutputError(f"{output}: folder {output.parent} does not exist")
    if output.exists():
        Library.open(output)  # not a library: refused before any work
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
            e = by_file.get(path)
            if e is None:
                todo.append((path, models))
                continue
            sha = measured_sha256(path, (e.stat, e.sha256) if e.stat else None)
            want = models if sha == e.sha256 else sorted({*models, *e.fits})
            missing = [m for m in want if sha != e.sha256 or m not in e.fits
                       or e.fits[m].metric != metric or e.fits[m].sha256 != sha]
            if missing:
                todo.append((path, missing))
            else:
                report.reused.append(e.name)
        results = _fit_all(todo, metric, workers, dask, progress, bar)
        _write(output, old, by_file, results, report)
    report.wall = time.perf_counter() - t0
    return report


def _fit_all(todo, metric, workers, dask, progress, bar) -> list[dict]:
    from concurrent.futures import as_completed

    from ..library.worker import executor, fit_file

    if not todo:
        return []
    from concurrent.futures.process import BrokenProcessPool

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


def _write(output: Path, old: Library, by_file: dict, results: list[dict],
           report: BuildReport) -> None:
    from pxr import Sdf, Usd, UsdGeom

    from ..files import atomic_write
    from ..fit import Fit
    from .build import define_measured_material

    if not results and not report.removed and output.exists():
        return  # nothing changed: the file is left as it is
    layer = Sdf.Layer.CreateAnonymous(".usda")
    if output.exists():
        layer.ImportFromString(output.read_text())
    stage = Usd.Stage.Open(layer)
    root = UsdGeom.Scope.Define(stage, ROOT).GetPrim()
    stage.SetDefaultPrim(root)
    root.SetCustomDataByKey(_MARKER, {"version": LIBRARY_VERSION})
    for name in report.removed:
        stage.RemovePrim(f"{ROOT}/{name}")
    taken = set(old.entries) - set(report.removed)
    for r in results:
        path = Path(r["path"])
        e = by_file.get(path)
        if e is None:
            name = _unique_name(path.name.split(".")[0], taken)
            prim = define_measured_material(root, name, _asset(output, path),
                                            r["format"]).GetPrim()
        else:
            name = e.name
            prim = stage.GetPrimAtPath(f"{ROOT}/{name}")
        A.write_measured_sha(prim, r["sha256"], file_stat(path))
        for d in r["fits"].values():
            A.write_fit(prim, Fit.from_dict(d), r["sha256"])
        report.fitted.append(name)
        report.seconds[name] = float(r["seconds"])
    A.stamp_layer(layer)
    text = layer.ExportToString()
    with atomic_write(output) as f:
        f.write(text.encode())
