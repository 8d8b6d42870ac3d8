"""The library store: a folder of measured materials and their fits (:class:`Database`), its
index and lock, nearest materials in parameter space, and large edits applied to the nearest
material(s) (:func:`edit_nearest`, method 4b) instead of stretching one far from its measurement.

Storage
-------
A database is a folder with ``index.json`` (written atomically)::

    {"version": 1, "materials": {NAME: {"file": "materials/NAME.binary", "sha256": ...,
                                        "format": "merl", "fits": {MODEL: Fit.to_dict()}}}}

:meth:`Database.add` copies the measured file into ``materials/`` (unless it already lies in
the folder) and fits it; adding a file whose hash matches the stored one reuses its fits.

Concurrent writers (two ``usdbrdf db add`` at once) lose nothing: every change takes an
exclusive lock (:func:`brdf_usd.files.exclusive_lock`: ``flock`` on POSIX, ``LockFileEx`` on
Windows; a planted link refused, never truncated) on ``.index.lock`` in the folder, re-reads
``index.json``, applies only its own entry and rewrites the index atomically. Fits run
outside the lock, so parallel adds still fit in parallel.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import replace as dc_replace
from pathlib import Path

from ..errors import (
    DatabaseError,
    HashMismatchError,
    OutputError,
    ParameterValueError,
    choices,
)
from ..files import atomic_write, exclusive_lock, sha256_file
from ..fit import Fit
from ..measured.base import MeasuredBrdf
from ..models import resolve
from ..models.base import Value
from ..models.space import ParameterIndex
from .interpolate import blend_tables, check_same_sampling

#: Version of the ``index.json`` layout.
INDEX_VERSION = 1
INDEX_NAME = "index.json"
LOCK_NAME = ".index.lock"
MATERIALS_DIR = "materials"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class Database:
    """A folder-backed library of measured materials and their fits (module docstring).

    Use :meth:`open`; the index is read then, and re-read under the database's lock before
    every change, which rewrites it atomically (module docstring).
    """

    def __init__(self, folder: Path, materials: dict):
        self.folder = Path(folder)
        self._materials = materials

    # -- opening and saving

    @classmethod
    def open(cls, folder: str | os.PathLike, create: bool = False) -> Database:
        """Open the database in ``folder``; ``create=True`` makes an empty one if absent."""
        folder = Path(folder)
        index = folder / INDEX_NAME
        if not index.exists():
            if not create:
                raise DatabaseError(f"{folder}: not a material database (no {INDEX_NAME}); "
                                    "create one with `usdbrdf db add`")
            if folder.exists() and not folder.is_dir():
                raise OutputError(f"{folder}: exists and is not a folder")
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(f"{folder}: cannot create the database ({exc.strerror})") \
                    from None
            db = cls(folder, {})
            with db._locked():  # another process may have made it meanwhile: keep its index
                if not index.exists():
                    db._save()
            return db
        return cls(folder, _read_index(index))

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        """Hold the database's write lock, with the index re-read into ``self``; a change made
        inside is saved (:meth:`_save`) before the lock is let go."""
        with exclusive_lock(self.folder / LOCK_NAME, what="database lock"):
            index = self.folder / INDEX_NAME
            if index.exists():
                self._materials = _read_index(index)
            yield

    def _save(self) -> None:
        self.__dict__.pop("_indexes", None)
        data = {"version": INDEX_VERSION, "materials": self._materials}
        with atomic_write(self.folder / INDEX_NAME) as f:
            f.write((json.dumps(data, indent=2, sort_keys=True) + "\n").encode())

    # -- queries

    @property
    def names(self) -> list[str]:
        """Material names, sorted."""
        return sorted(self._materials)

    def __contains__(self, name: str) -> bool:
        return name in self._materials

    def __len__(self) -> int:
        return len(self._materials)

    def entry(self, name: str) -> dict:
        """The index record of a material (a copy); the error lists the valid names."""
        if name not in self._materials:
            raise DatabaseError(
                f"{self.folder}: no material {name!r}; valid materials: {choices(self.names)}"
            )
        return json.loads(json.dumps(self._materials[name]))

    def path(self, name: str) -> Path:
        """Path of the stored measured file of a material."""
        return self.folder / self.entry(name)["file"]

    def load(self, name: str) -> MeasuredBrdf:
        """The stored measured BRDF; :class:`HashMismatchError` if the file changed."""
        from ..measured import load

        rec = self.entry(name)
        path = self.folder / rec["file"]
        if not path.exists():
            raise DatabaseError(f"{self.folder}: material {name!r}: file {path} is missing")
        if sha256_file(path) != rec["sha256"]:
            raise HashMismatchError(
                f"{path}: material {name!r} no longer matches the hash its fits were made on; "
                "add the file again to refit"
            )
        return load(path)

    def models(self, name: str) -> list[str]:
        """Models fitted for a material."""
        return sorted(self.entry(name)["fits"])

    def fit(self, name: str, model: str = "ggx", metric: str = "log") -> Fit:
        """The stored fit of a material (fitted and stored on first use)."""
        rec = self.entry(name)
        m = resolve(model)
        stored = rec["fits"].get(m.name)
        if stored is not None:
            return Fit.from_dict(stored)
        f = self._fit(self.load(name), m.name, metric, rec["sha256"])
        with self._locked():
            now = self._materials.get(name)
            if now is not None and now.get("sha256") == rec["sha256"]:
                now.setdefault("fits", {})[m.name] = f.to_dict()
                self._save()
        return f

    @staticmethod
    def _fit(measured: MeasuredBrdf, model: str, metric: str, sha: str) -> Fit:
        from ..fit import fit

        return dc_replace(fit(measured, model=model, metric=metric), measured_sha256=sha)

    # -- changes

    def add(
        self,
        path: str | os.PathLike,
        name: str | None = None,
        models: Iterable[str] = ("ggx",),
        metric: str = "log",
    ) -> str:
        """Add (or update) a measured file and fit it; returns the material's name.

        The file is copied into ``materials/`` unless it already lies in the database folder.
        Fits of a name whose stored hash equals the file's (same model and metric) are reused.
        """
        from ..measured import load

        path = Path(path)
        name = path.name.split(".")[0] if name is None else name
        if not _NAME_RE.match(name or ""):
            raise ParameterValueError(
                f"material name {name!r}: use letters, digits, '.', '_' or '-' (not first)"
            )
        models = [resolve(m).name for m in models]
        measured = load(path)  # FormatError / UnknownFormatError name the file
        sha = sha256_file(path)
        old = self._materials.get(name)
        fits: dict = {}
        if old is not None and old.get("sha256") == sha:
            fits = {k: v for k, v in old.get("fits", {}).items() if v.get("metric") == metric}
        for model in models:
            if model not in fits:
                fits[model] = self._fit(measured, model, metric, sha).to_dict()
        with self._locked():  # the index as it is now, so others' entries are kept
            rel = self._store(path, name, self._materials.get(name))
            self._materials[name] = {"file": rel, "sha256": sha, "format": measured.format,
                                     "fits": fits}
            self._save()
        return name

    def _store(self, path: Path, name: str, old: dict | None) -> str:
        root = self.folder.resolve()
        src = path.resolve()
        if src.is_relative_to(root):
            return src.relative_to(root).as_posix()
        ext = "".join(path.suffixes) or ".bin"
        rel = f"{MATERIALS_DIR}/{name}{ext}"
        dest = self.folder / rel
        dest.parent.mkdir(exist_ok=True)
        with atomic_write(dest) as out, open(src, "rb") as inp:
            shutil.copyfileobj(inp, out, 1 << 20)
        if old is not None and old.get("file") != rel and old["file"].startswith(MATERIALS_DIR):
            (self.folder / old["file"]).unlink(missing_ok=True)
        return rel

    def remove(self, name: str) -> None:
        """Remove a material (and its copied file) from the database."""
        self.entry(name)
        with self._locked():
            rec = self._materials.pop(name, None)
            if rec is None:
                return
            self._save()
        if rec["file"].startswith(f"{MATERIALS_DIR}/"):
            (self.folder / rec["file"]).unlink(missing_ok=True)

    # -- neighbours

    def nearest(
        self, model: str, params: Mapping[str, Value], k: int = 2, metric: str = "log",
        base: Mapping[str, Value] | None = None,
    ) -> list[tuple[str, float]]:
        """The ``k`` materials whose ``model`` fits are nearest to ``params``.

        Every parameter of the model is compared (:class:`~brdf_usd.models.space.
        ParameterIndex`): those ``params`` does not give are taken from ``base`` (the fit of
        the material an edit starts from) or else from the median of the database's fits.
        Returns ``[(name, distance), ...]`` nearest first (ties by name). The index is built
        once per model and metric while the database is open.
        """
        m = resolve(model)
        if not self._materials:
            raise DatabaseError(f"{self.folder}: the database is empty; add materials first")
        if int(k) < 1:
            raise ParameterValueError(f"k {k!r}: must be at least 1")
        if not params:
            raise ParameterValueError(
                f"nearest: give at least one {m.name} parameter; valid: {choices(m.names)}"
            )
        for n in params:
            m.parameter(n)
        return self.index(m.name, metric).query(params, k=k, base=base)

    def index(self, model: str = "ggx", metric: str = "log") -> ParameterIndex:
        """The nearest-neighbour index of the ``model`` fits (built on first use)."""
        m = resolve(model)
        key = (m.name, metric)
        cache = self.__dict__.setdefault("_indexes", {})
        if key not in cache:
            cache[key] = ParameterIndex(m, [(n, self.fit(n, m.name, metric).params)
                                            for n in self.names])
        return cache[key]


def _read_index(index: Path) -> dict:
    """The ``materials`` of an index file; :class:`DatabaseError` if it is not one."""
    try:
        data = json.loads(index.read_text())
        materials = data["materials"]
        if not isinstance(materials, dict) or data.get("version") != INDEX_VERSION:
            raise ValueError("unexpected layout")
    except (ValueError, KeyError, TypeError, OSError) as exc:
        raise DatabaseError(f"{index}: not a material database index ({exc})") from None
    return materials


def edit_nearest(
    db: Database,
    model: str,
    target_params: Mapping[str, Value],
    k: int = 1,
    blend: float | str = 0.0,
) -> MeasuredBrdf:
    """Apply an edit to the nearest library material(s) instead of stretching one (method 4b).

    Parameters
    ----------
    db : the database.
    model : model whose fits are compared and edited.
    target_params : the edited parameters ``p_e`` (those not given keep each chosen material's
        fitted values; they are compared at the library median, :meth:`Database.nearest`).
    k : 1 (the nearest material) or 2 (the two nearest, inverse-distance weighted; a material
        at distance 0 is used alone).
    blend : large-edit blend of each edit.

    Returns
    -------
    ``edit(m_f, fit_f, p_e)`` for the nearest ``f``, or the weighted average of two such edits
    (same format and sampling required, else :class:`FormatError` naming both).
    """
    from ..edit import edit

    if k not in (1, 2):
        raise ParameterValueError(f"k {k!r}: must be 1 or 2")
    near = db.nearest(model, target_params, k=k)
    results, dists = [], []
    tables = [(n, db.load(n)) for n, _ in near]
    if len(tables) == 2:
        check_same_sampling(tables[0][1], tables[1][1], (f"material {near[0][0]!r}",
                                                    f"material {near[1][0]!r}"))
    for (name, dist), (_, measured) in zip(near, tables, strict=True):
        results.append(edit(measured, db.fit(name, model), target_params, blend))
        dists.append(dist)
    if len(results) == 1 or dists[0] == 0.0:
        return results[0]
    inv = [1.0 / d for d in dists]
    return blend_tables(results, [w / sum(inv) for w in inv])
