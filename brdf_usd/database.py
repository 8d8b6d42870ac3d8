"""A library of measured materials and their fits: nearest neighbours, large edits, interpolation.

Parameter space
---------------
Distances, interpolation and neighbours live in each parameter's own space
(:attr:`brdf_usd.models.base.Parameter.space`), each normalised so parameters are comparable:

- ``"log"`` scalars: ``|ln p - ln q| / (ln hi - ln lo)`` (so ``d(0.1, 0.2) == d(0.2, 0.4)``);
- ``"linear"`` scalars: ``|p - q| / (hi - lo)``;
- ``"perceptual"`` colours: the Euclidean distance in neutral-aligned Oklab
  (:func:`brdf_usd.colour.rgb_to_lch` in Cartesian form) divided by the lightness range of the
  greys inside the parameter's bounds (black to white for ``[0, 1]``);
- other colours: per-channel as for scalars, the RMS over the channels.

The distance of two parameter sets is the root sum of squares over the parameters compared
(all the model's, or those given). Interpolation ``p1 + t (p2 - p1)`` is linear in the same
spaces (Oklab for perceptual colours, mapped back into the bounds); ``t_i = 0`` and ``t_i = 1``
give ``p1`` and ``p2`` exactly.

Large edits (method 4b)
-----------------------
:func:`edit_nearest` applies the edit to the library material whose fit is nearest to the
target (or to the two nearest, blended with inverse-distance weights) instead of stretching one
material far from its measurement.

Interpolation (method 5)
------------------------
:func:`interpolate` edits both materials to ``p_I`` and averages the two results with weights
``w1 = d(p_I, p2) / (d(p_I, p1) + d(p_I, p2))``, ``w2 = 1 - w1``, so ``t = 0`` returns material 1
and ``t = 1`` material 2 bit-exactly.

Storage
-------
A database is a folder with ``index.json`` (written atomically)::

    {"version": 1, "materials": {NAME: {"file": "materials/NAME.binary", "sha256": ...,
                                        "format": "merl", "fits": {MODEL: Fit.to_dict()}}}}

:meth:`Database.add` copies the measured file into ``materials/`` (unless it already lies in
the folder) and fits it; adding a file whose hash matches the stored one reuses its fits.

Concurrent writers (two ``usdbrdf db add`` at once) lose nothing: every change takes an
exclusive ``fcntl.flock`` on ``.index.lock`` in the folder (opened without following links,
never truncated; POSIX), re-reads ``index.json``, applies only its own entry and rewrites the
index atomically. Fits run outside the lock, so parallel adds still fit in parallel.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import re
import shutil
import stat
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import replace as dc_replace
from pathlib import Path

import numpy as np

from .errors import (
    DatabaseError,
    FormatError,
    HashMismatchError,
    OutputError,
    ParameterValueError,
    choices,
)
from .files import atomic_write, sha256_file
from .fit import Fit
from .measured.base import MeasuredBrdf
from .models import MODELS
from .models.base import Model, Parameter, Params, Value

#: Version of the ``index.json`` layout.
INDEX_VERSION = 1
INDEX_NAME = "index.json"
LOCK_NAME = ".index.lock"
MATERIALS_DIR = "materials"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


# -- parameter space ----------------------------------------------------------------------


def _model(model: str | Model) -> Model:
    return model if isinstance(model, Model) else MODELS[model]


def _lab(rgb) -> np.ndarray:
    from .colour import rgb_to_lch

    L, C, h = np.moveaxis(rgb_to_lch(np.asarray(rgb, np.float64)), -1, 0)
    hr = np.radians(h)
    return np.stack([L, C * np.cos(hr), C * np.sin(hr)], axis=-1)


def _colour_scale(spec: Parameter) -> float:
    from .colour import lightness_range

    lo, hi = lightness_range((max(0.0, float(spec.bounds[0])), float(spec.bounds[1])))
    return hi - lo


def _log(v: np.ndarray, spec: Parameter) -> np.ndarray:
    floor = max(float(spec.bounds[0]), 1e-12)
    return np.log(np.maximum(v, floor))


def _to_space(spec: Parameter, value: Value) -> np.ndarray:
    """A parameter value as coordinates in its space, normalised to unit range."""
    v = np.atleast_1d(np.asarray(value, np.float64))
    lo, hi = (float(b) for b in spec.bounds)
    if spec.kind == "colour" and spec.space == "perceptual":
        return _lab(v) / _colour_scale(spec)
    if spec.space == "log":
        out = _log(v, spec) / (math.log(hi) - math.log(max(lo, 1e-12)))
    else:
        out = v / (hi - lo)
    return out / math.sqrt(v.size)  # colours: RMS over channels


def distance(
    model: str | Model,
    p: Mapping[str, Value],
    q: Mapping[str, Value],
    names: Iterable[str] | None = None,
) -> float:
    """Normalised distance of two parameter sets in the parameters' own spaces.

    Parameters
    ----------
    model : model name or :class:`~brdf_usd.models.base.Model`.
    p, q : parameters; missing ones take the model's defaults.
    names : parameters to compare (default: all of the model's).

    Returns
    -------
    ``sqrt(sum_i d_i^2)`` with ``d_i`` each parameter's normalised distance (module docstring).
    """
    m = _model(model)
    pc, qc = m.check(p), m.check(q)
    names = m.names if names is None else tuple(names)
    total = 0.0
    for name in names:
        spec = m.parameter(name)
        diff = _to_space(spec, pc[name]) - _to_space(spec, qc[name])
        total += float(np.sum(diff * diff))
    return math.sqrt(total)


def check_t(model: Model, t: float | Mapping[str, float]) -> dict[str, float]:
    """``t`` (a float or a dict by parameter, ``"*"`` for the rest, else 0.5) as a checked
    dict over every parameter; :class:`ParameterValueError` outside [0, 1]."""
    def one(value, where: str) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParameterValueError(f"{where} {value!r}: expected a number in [0, 1]") from None
        if not 0.0 <= v <= 1.0:  # also rejects NaN
            raise ParameterValueError(f"{where} {value!r}: must be in [0, 1]")
        return v

    if isinstance(t, Mapping):
        out = {n: 0.5 for n in model.names}
        default = t.get("*")
        if default is not None:
            out = {n: one(default, "t") for n in model.names}
        for name, value in t.items():
            if name == "*":
                continue
            model.parameter(name)
            out[name] = one(value, f"t for {model.name} parameter {name!r}")
        return out
    v = one(t, "t")
    return {n: v for n in model.names}


def lerp_params(
    model: str | Model,
    p1: Mapping[str, Value],
    p2: Mapping[str, Value],
    t: float | Mapping[str, float],
) -> Params:
    """``p1 + t (p2 - p1)`` in each parameter's space; ``t`` a float or a dict by parameter.

    A dict may give ``"*"`` for the parameters it does not name (else 0.5). ``t_i`` outside
    [0, 1] raises :class:`ParameterValueError`. ``t_i = 0`` / ``1`` return ``p1`` / ``p2`` exactly.
    """
    m = _model(model)
    a, b = m.check(p1), m.check(p2)
    ts = check_t(m, t)
    out: dict[str, Value] = {}
    for spec in m.parameters:
        ti, va, vb = ts[spec.name], a[spec.name], b[spec.name]
        if ti == 0.0 or va == vb:
            out[spec.name] = va
            continue
        if ti == 1.0:
            out[spec.name] = vb
            continue
        x = np.atleast_1d(np.asarray(va, np.float64))
        y = np.atleast_1d(np.asarray(vb, np.float64))
        lo, hi = (float(v) for v in spec.bounds)
        if spec.kind == "colour" and spec.space == "perceptual":
            from .colour import lch_to_rgb

            lab = _lab(x) + ti * (_lab(y) - _lab(x))
            L, A, B = lab
            lch = np.array([L, math.hypot(A, B), math.degrees(math.atan2(B, A)) % 360.0])
            v = np.clip(lch_to_rgb(lch), lo, hi)
        elif spec.space == "log":
            lx, ly = _log(x, spec), _log(y, spec)
            v = np.clip(np.exp(lx + ti * (ly - lx)), lo, hi)
        else:
            v = np.clip(x + ti * (y - x), lo, hi)
        out[spec.name] = tuple(float(c) for c in v) if spec.kind == "colour" else float(v[0])
    return m.check(out)


# -- blending measured tables -------------------------------------------------------------


def check_same_sampling(a: MeasuredBrdf, b: MeasuredBrdf, what: tuple[str, str]) -> None:
    """:class:`FormatError` naming both (``what``) unless ``a`` and ``b`` share format and
    sampling."""
    if a.format != b.format:
        raise FormatError(
            f"{what[0]} is {a.format!r} and {what[1]} is {b.format!r}: blending needs two "
            "measured files of the same format and sampling (e.g. MERL and MERL)"
        )
    same = a.coefficients.shape == b.coefficients.shape
    if same and a.format != "merl":  # every MERL table shares its sampling
        wa, oa = a.directions
        wb, ob = b.directions
        same = np.array_equal(wa, wb) and np.array_equal(oa, ob)
        same = same and np.array_equal(np.broadcast_to(a.factors, a.coefficients.shape),
                                       np.broadcast_to(b.factors, b.coefficients.shape))
    if not same:
        raise FormatError(
            f"{what[0]} and {what[1]} are both {a.format!r} but sampled differently "
            f"({a.coefficients.shape[0]} and {b.coefficients.shape[0]} coefficients); "
            "blending needs the same sampling"
        )


def _blend(tables: list[MeasuredBrdf], weights: list[float]) -> MeasuredBrdf:
    """Weighted average of coefficients where all are measured; where only some are, their
    weighted average; where none, unmeasured (MERL: the union of the masks; other formats keep
    the first table's unmeasured coefficients). A weight of 1 returns that table itself."""
    for tab, w in zip(tables, weights, strict=True):
        if w == 1.0:
            return tab
    num = np.zeros(tables[0].coefficients.shape)
    den = np.zeros_like(num)
    for tab, w in zip(tables, weights, strict=True):
        ok = tab.valid
        num += np.where(ok, w * np.nan_to_num(tab.coefficients), 0.0)
        den += np.where(ok, w, 0.0)
    any_ok = den > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(any_ok, num / np.where(any_ok, den, 1.0), 0.0)
    first = tables[0]
    if first.format == "merl":
        from .measured.merl import MerlBrdf

        factors = np.broadcast_to(first.factors, c.shape)
        return MerlBrdf.from_values(c / factors, any_ok)
    return first.replace(np.where(first.valid, c, first.coefficients))


# -- method 5: interpolation --------------------------------------------------------------


def interpolation_weights(
    model: str | Model,
    p1: Mapping[str, Value],
    p2: Mapping[str, Value],
    t: float | Mapping[str, float],
) -> tuple[Params, float, float]:
    """``(p_I, w1, w2)`` of :func:`interpolate`: the interpolated parameters and the weights
    ``w1 = d(p_I, p2) / (d(p_I, p1) + d(p_I, p2))``, ``w2 = 1 - w1`` (``w1 = 1`` exactly when
    ``p_I == p1``, ``w2 = 1`` when ``p_I == p2``; equal fits weigh by the mean ``t``)."""
    m = _model(model)
    p1, p2 = m.check(p1), m.check(p2)
    pi = lerp_params(m, p1, p2, t)
    if pi == p1 and pi != p2:
        return pi, 1.0, 0.0
    if pi == p2 and pi != p1:
        return pi, 0.0, 1.0
    d1, d2 = distance(m, pi, p1), distance(m, pi, p2)
    if d1 + d2 == 0.0:
        w2 = float(np.mean(list(check_t(m, t).values())))
    else:
        w2 = d1 / (d1 + d2)
    return pi, 1.0 - w2, w2


def interpolate(
    m1: MeasuredBrdf,
    f1: Fit,
    m2: MeasuredBrdf,
    f2: Fit,
    t: float | Mapping[str, float],
    blend: float | str = 0.0,
) -> MeasuredBrdf:
    """Interpolate two measured materials through their fits (method 5 of DESIGN.md).

    Parameters
    ----------
    m1, m2 : the measured materials (same format and sampling, else :class:`FormatError`).
    f1, f2 : their fits, of the same model.
    t : in [0, 1], a float or a dict by parameter name (``"*"`` for the rest).
    blend : large-edit blend of each edit (:func:`brdf_usd.edit.edit`).

    Returns
    -------
    ``w1 edit(m1, f1, p_I) + w2 edit(m2, f2, p_I)`` with ``p_I = p1 + t (p2 - p1)`` and
    ``w1 = d(p_I, p2) / (d(p_I, p1) + d(p_I, p2))``; ``t = 0`` gives ``m1``, ``t = 1`` ``m2``.
    """
    from .edit import edit

    if f1.model != f2.model:
        raise ParameterValueError(
            f"interpolation needs two fits of the same model, got {f1.model!r} and {f2.model!r}"
        )
    check_same_sampling(m1, m2, (_label(m1, "material 1"), _label(m2, "material 2")))
    m = _model(f1.model)
    p1, p2 = m.check(f1.params), m.check(f2.params)
    pi, w1, w2 = interpolation_weights(m, p1, p2, t)
    if w1 == 1.0:
        return edit(m1, f1, pi, blend) if pi != p1 else m1
    if w2 == 1.0:
        return edit(m2, f2, pi, blend) if pi != p2 else m2
    return _blend([edit(m1, f1, pi, blend), edit(m2, f2, pi, blend)], [w1, w2])


def _label(m: MeasuredBrdf, default: str) -> str:
    path = getattr(m, "path", None)
    return str(path) if path else default


# -- the database -------------------------------------------------------------------------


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
        fd = _open_lock(self.folder / LOCK_NAME)
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX)
            index = self.folder / INDEX_NAME
            if index.exists():
                self._materials = _read_index(index)
            yield
        finally:
            os.close(fd)  # releases the flock

    def _save(self) -> None:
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
        from .measured import load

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
        m = _model(model)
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
        from .fit import fit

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
        from .measured import load

        path = Path(path)
        name = path.name.split(".")[0] if name is None else name
        if not _NAME_RE.match(name or ""):
            raise ParameterValueError(
                f"material name {name!r}: use letters, digits, '.', '_' or '-' (not first)"
            )
        models = [_model(m).name for m in models]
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
        self, model: str, params: Mapping[str, Value], k: int = 2, metric: str = "log"
    ) -> list[tuple[str, float]]:
        """The ``k`` materials whose ``model`` fits are nearest to ``params``.

        Only the parameters given in ``params`` are compared (all, if it names them all).
        Returns ``[(name, distance), ...]`` nearest first (ties by name).
        """
        m = _model(model)
        if not self._materials:
            raise DatabaseError(f"{self.folder}: the database is empty; add materials first")
        if int(k) < 1:
            raise ParameterValueError(f"k {k!r}: must be at least 1")
        names = [m.parameter(n).name for n in params]
        if not names:
            raise ParameterValueError(
                f"nearest: give at least one {m.name} parameter; valid: {choices(m.names)}"
            )
        target = m.check(params)
        out = [(n, distance(m, target, self.fit(n, m.name, metric).params, names))
               for n in self.names]
        out.sort(key=lambda item: (item[1], item[0]))
        return out[: int(k)]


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


def _open_lock(path: Path) -> int:
    """Open (or create) a lock file without following links; refuse anything but a regular
    file with one link (its target would be the lock's, never written to either way)."""
    flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        why = "it is a symbolic link; remove it" if exc.errno == errno.ELOOP else exc.strerror
        raise OutputError(f"{path}: cannot open the database lock ({why})") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
        os.close(fd)
        raise OutputError(f"{path}: cannot use the database lock (not a regular file with one "
                          "link; remove it)")
    return fd


# -- method 4b: large edits through the database ------------------------------------------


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
        fitted values; only the given ones are compared).
    k : 1 (the nearest material) or 2 (the two nearest, inverse-distance weighted; a material
        at distance 0 is used alone).
    blend : large-edit blend of each edit.

    Returns
    -------
    ``edit(m_f, fit_f, p_e)`` for the nearest ``f``, or the weighted average of two such edits
    (same format and sampling required, else :class:`FormatError` naming both).
    """
    from .edit import edit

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
    return _blend(results, [w / sum(inv) for w in inv])


__all__ = [
    "Database",
    "DatabaseError",
    "check_same_sampling",
    "check_t",
    "distance",
    "edit_nearest",
    "interpolate",
    "interpolation_weights",
    "lerp_params",
]
