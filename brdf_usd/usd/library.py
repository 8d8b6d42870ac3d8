"""The material library: one USD stage, one Material per measured file, with
``MeasuredBrdfAPI`` and its fits authored exactly as on any asset. This module reads and writes
that stage; filling it (``usdbrdf db build`` / ``db add`` / ``db convert``) is
:mod:`brdf_usd.library`.

Layout of ``library.usda``::

    /Library                      Scope, customData usdbrdf:library = {version: 1}
    /Library/<name>               Material, MeasuredBrdfAPI (file relative to the library),
                                  brdf:measured:sha256, BrdfFitAPI:<model> per fitted model

The library references each measured file where it lies (relative to the library), never a
copy. Every change holds an exclusive lock (:func:`brdf_usd.files.exclusive_lock`) on
``.<library>.lock`` beside it, re-reads the library under it and rewrites it atomically
(:func:`write_library`), so concurrent writers lose nothing. Tables are never held by the
library: an entry loads its table on demand (:meth:`LibraryEntry.load`), checked against the
hash its fits were made on.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from ..errors import (
    DatabaseError,
    HashMismatchError,
    OutputError,
    StageError,
    choices,
)
from . import author as A
from .stage import MeasuredMaterial, file_stat, find_materials, measured_sha256

#: Version of the library layout (``customData["usdbrdf"]["library"]["version"]`` on the root).
LIBRARY_VERSION = 1
ROOT = "/Library"
_MARKER = "usdbrdf:library"
#: What a library file may be named.
SUFFIXES = (".usda", ".usd", ".usdc")
#: The index of the JSON material folder of usdbrdf before the library was a stage: such a
#: folder is converted once (:mod:`brdf_usd.library.convert`, ``usdbrdf db convert``).
JSON_INDEX = "index.json"


def lock_path(library: str | os.PathLike) -> Path:
    """The lock file of a library: ``.<name>.lock`` beside it."""
    p = Path(library)
    return p.with_name(f".{p.name}.lock")


@contextlib.contextmanager
def library_lock(library: str | os.PathLike) -> Iterator[None]:
    """Hold the exclusive lock of a library (blocking until other writers let it go)."""
    from ..files import exclusive_lock

    with exclusive_lock(lock_path(library), what="library lock"):
        yield


def check_library_path(path: str | os.PathLike) -> Path:
    """``path`` as a library to create or update: a USD file name in an existing folder, and a
    library already when it exists (refused before any work otherwise)."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise OutputError(f"{path}: the library is a USD stage; name it *.usda")
    if not path.parent.resolve().is_dir():
        raise OutputError(f"{path}: folder {path.parent} does not exist")
    if path.exists():
        Library.open(path)
    return path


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
        if path.is_dir() and (path / JSON_INDEX).is_file():
            raise DatabaseError(f"{path}: a JSON material folder of an earlier usdbrdf; convert "
                                f"it once with `usdbrdf db convert {path} -o library.usda`")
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


# -- writing -----------------------------------------------------------------------------------


@dataclass
class Update:
    """A material a write defines or changes: its name, measured file (resolved), format, the
    hash of the content and the fits (:class:`brdf_usd.fit.Fit`) made on it."""

    name: str
    file: Path
    format: str
    sha256: str
    fits: list = field(default_factory=list)


def asset_path(library: str | os.PathLike, file: str | os.PathLike) -> str:
    """The asset path of ``file`` as the library authors it: relative to the library."""
    rel = os.path.relpath(file, Path(library).resolve().parent)
    return Path(rel).as_posix() if rel.startswith("..") else "./" + Path(rel).as_posix()


def unique_name(stem: str, taken: set[str]) -> str:
    """A prim name made from ``stem`` (``gold-paint`` -> ``gold_paint``), not in ``taken``
    (``_2``, ``_3``, ... appended); added to ``taken``."""
    from pxr import Tf

    base = Tf.MakeValidIdentifier(stem)
    name, i = base, 2
    while name in taken:
        name, i = f"{base}_{i}", i + 1
    taken.add(name)
    return name


def check_name(name: str) -> str:
    """``name`` when it can name a library material (a USD prim name), else
    :class:`~brdf_usd.errors.ParameterValueError` saying what can."""
    from pxr import Sdf

    from ..errors import ParameterValueError

    if not isinstance(name, str) or not Sdf.Path.IsValidIdentifier(name):
        raise ParameterValueError(f"material name {name!r}: a library material is a USD prim; "
                                  "use letters, digits and '_' (not a digit first)")
    return name


def write_library(output: str | os.PathLike, removed: Sequence[str] = (),
                  updates: Sequence[Update] = ()) -> None:
    """Rewrite the library ``output`` atomically (created when absent): the materials in
    ``removed`` dropped, each of ``updates`` defined (or pointed at its file, when it names
    another) with its hash, file stat and fits. Call it holding :func:`library_lock`, with
    the updates made against the library as it is under that lock."""
    from pxr import Sdf, Usd, UsdGeom

    from ..files import atomic_write
    from . import schema as S
    from .build import define_measured_material

    output = Path(output)
    layer = Sdf.Layer.CreateAnonymous(".usda")
    if output.exists():
        layer.ImportFromString(output.read_text())
    stage = Usd.Stage.Open(layer)
    root = UsdGeom.Scope.Define(stage, ROOT).GetPrim()
    stage.SetDefaultPrim(root)
    root.SetCustomDataByKey(_MARKER, {"version": LIBRARY_VERSION})
    for name in removed:
        stage.RemovePrim(f"{ROOT}/{name}")
    for u in updates:
        asset = asset_path(output, u.file)
        prim = stage.GetPrimAtPath(f"{ROOT}/{u.name}")
        if not prim:
            prim = define_measured_material(root, u.name, asset, u.format).GetPrim()
        elif getattr(prim.GetAttribute(S.MEASURED_FILE).Get(), "path", None) != asset:
            prim.GetAttribute(S.MEASURED_FILE).Set(Sdf.AssetPath(asset))
            prim.GetAttribute(S.MEASURED_FORMAT).Set(u.format)
        A.write_measured_sha(prim, u.sha256, file_stat(u.file))
        for f in u.fits:
            A.write_fit(prim, f, u.sha256)
    A.stamp_layer(layer)
    text = layer.ExportToString()
    with atomic_write(output) as f:
        f.write(text.encode())
