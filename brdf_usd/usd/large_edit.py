"""Large edits of a stage material through a library (method 4b): when the edited parameters
lie nearer another library material's fit than the original's, the edit's transfer is applied to
that material's measurement as well, and the results blended.

The choice: the original fit ``p`` and the library fits ``p^f`` (same model; for a MERL
original MERL and RGL entries, an RGL one resampled on the MERL grid; for an RGL original RGL
entries of its sampling) are candidates; when the nearest library fit is nearer to the edited
``p^e`` than ``p`` is (:func:`brdf_usd.models.space.distance`), the two nearest candidates are
used, weighted by inverse distance ``w_i = (1/d_i) / sum_j (1/d_j)`` (one at distance 0 alone),
so that the change is smooth as ``p^e`` moves away from ``p``. The result is
``sum_i w_i edit(m_i, p_i, p^e)``.

The choice is stored on the Material, in the edits layer, in ``BrdfEditAPI`` (schema.usda):

- ``brdf:edit:library:file`` (asset): the library stage;
- ``brdf:edit:library:materials`` (string[]): the chosen library materials;
- ``brdf:edit:library:sha256`` (string[]): the hash of each one's file its fit was made on;
- ``brdf:edit:library:weights`` (double[]): their weights (the original's is 1 - their sum).

Publish reproduces it exactly; a library, entry or file that is missing or changed since the
edit is an error naming it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from ..errors import DatabaseError, HashMismatchError, StageError

LIB_FILE = "brdf:edit:library:file"
LIB_MATERIALS = "brdf:edit:library:materials"
LIB_SHA = "brdf:edit:library:sha256"
LIB_WEIGHTS = "brdf:edit:library:weights"
_ATTRS = (LIB_FILE, LIB_MATERIALS, LIB_SHA, LIB_WEIGHTS)


@dataclass(frozen=True)
class LibraryChoice:
    """The library materials an edit is applied to, with their weights (module docstring)."""

    library: Path
    materials: tuple[str, ...]
    sha256: tuple[str, ...]
    weights: tuple[float, ...]

    @property
    def original_weight(self) -> float:
        return max(0.0, 1.0 - sum(self.weights))

    def source_weights(self) -> tuple[float, ...]:
        return self.weights

    def entries(self, model: str, where: str) -> list:
        """The chosen library entries, checked (:func:`check_choice`)."""
        return check_choice(where, self, model)

    def to_dict(self) -> dict:
        return {"library": str(self.library), "original_weight": self.original_weight,
                "materials": [{"name": n, "sha256": s, "weight": w} for n, s, w in
                              zip(self.materials, self.sha256, self.weights, strict=True)]}


def _formats(original_format: str) -> tuple[str, ...]:
    return ("merl", "rgl") if original_format == "merl" else (original_format,)


def choose(library, model: str, edited: Mapping, original: Mapping, original_format: str,
           original_sha256: str, k: int = 2) -> LibraryChoice | None:
    """The :class:`LibraryChoice` for edited parameters, or None when the original's fit is
    at least as near as every library material's (module docstring). ``library``: a
    :class:`brdf_usd.usd.library.Library`; the original's own entry (same hash) is skipped."""
    from ..models.space import distance

    if k not in (1, 2):
        raise DatabaseError(f"k {k!r}: must be 1 or 2")
    index = library.index(model, _formats(original_format))
    found = [(n, d) for n, d in index.query(edited, k=min(len(index), k + 1))
             if library.entry(n).sha256 != original_sha256][:k]
    d0 = distance(model, edited, original)
    if not found or found[0][1] >= d0:
        return None
    cands = sorted([*found, ("", d0)], key=lambda c: c[1])[:k]
    if cands[0][1] == 0.0:
        cands = cands[:1]
    inv = [1.0 / d if d > 0 else 1.0 for _, d in cands]
    weights = [w / sum(inv) for w in inv]
    chosen = [(n, w) for (n, _), w in zip(cands, weights, strict=True) if n]
    return LibraryChoice(
        library=Path(library.path).resolve(),
        materials=tuple(n for n, _ in chosen),
        sha256=tuple(library.entry(n).sha256 for n, _ in chosen),
        weights=tuple(float(w) for _, w in chosen))


def write_choice(prim, choice: LibraryChoice | None, layer) -> None:
    """Author (or, for None, clear) the choice on ``prim`` in the current edit target."""
    from pxr import Sdf, Vt

    from .author import anchored

    if choice is None:
        for name in _ATTRS:
            attr = prim.GetAttribute(name)
            if attr and attr.HasAuthoredValue():
                attr.Clear()
        return
    prim.CreateAttribute(LIB_FILE, Sdf.ValueTypeNames.Asset).Set(
        Sdf.AssetPath(anchored(layer, choice.library)))
    prim.CreateAttribute(LIB_MATERIALS, Sdf.ValueTypeNames.StringArray).Set(
        Vt.StringArray(list(choice.materials)))
    prim.CreateAttribute(LIB_SHA, Sdf.ValueTypeNames.StringArray).Set(
        Vt.StringArray(list(choice.sha256)))
    prim.CreateAttribute(LIB_WEIGHTS, Sdf.ValueTypeNames.DoubleArray).Set(
        Vt.DoubleArray(list(choice.weights)))


def read_choice(prim) -> LibraryChoice | None:
    """The stored choice of a Material (None when its edit uses no library)."""
    attr = prim.GetAttribute(LIB_FILE)
    value = attr.Get() if attr else None
    if value is None or not value.path:
        return None
    where = f"{prim.GetPath()}: {LIB_FILE} {value.path!r}"
    if not value.resolvedPath:
        raise DatabaseError(f"{where}: the library of this edit does not resolve; nothing "
                            "can be published until it is back (or the edit is redone)")
    names = list(prim.GetAttribute(LIB_MATERIALS).Get() or [])
    shas = list(prim.GetAttribute(LIB_SHA).Get() or [])
    weights = [float(w) for w in (prim.GetAttribute(LIB_WEIGHTS).Get() or [])]
    if not (len(names) == len(shas) == len(weights)) or not names:
        raise StageError(f"{prim.GetPath()}: {LIB_MATERIALS}, {LIB_SHA} and {LIB_WEIGHTS} "
                         "must be non-empty lists of one length")
    return LibraryChoice(Path(value.resolvedPath), tuple(names), tuple(shas), tuple(weights))


def check_choice(where: str, choice: LibraryChoice, model: str):
    """The library entries of a stored choice, checked: each exists, has a ``model`` fit
    made on the recorded hash, and its file still has that content; otherwise one error naming
    the material (:class:`DatabaseError` or :class:`HashMismatchError`); ``where`` (the prim)
    starts the message."""
    from .library import Library

    lib = Library.open(choice.library)
    entries = []
    for name, sha in zip(choice.materials, choice.sha256, strict=True):
        if name not in lib.entries:
            raise DatabaseError(f"{where}: its edit uses library material {name!r}, "
                                f"which {choice.library} no longer has; redo the edit with "
                                "--library")
        e = lib.entry(name)
        f = e.fit(model)
        if e.sha256 != sha or f.sha256 != sha:
            raise HashMismatchError(
                f"{where}: library material {name!r} was refitted on another file "
                f"(sha256 {e.sha256[:12]}, the edit used {sha[:12]}); redo the edit with "
                "--library")
        e.check()
        entries.append(e)
    return entries


def library_edited_table(measured, model: str, own_edit, params: Mapping,
                         blend: float | str, transfer: str, entries, choice):
    """``w_0 own_edit + sum_i w_i edit(m_i, p_i, params)`` over the entries of a choice (a
    :class:`LibraryChoice`, or an interpolation's :class:`~brdf_usd.usd.interpolate.
    SourceChoice`): tables loaded one at a time; an RGL entry of a MERL original resampled on
    the MERL grid."""
    from ..edit import EditSession
    from ..edit.interpolate import blend_tables, check_same_sampling
    from ..measured.convert import to_merl

    tables, weights = [], []
    if choice.original_weight > 0:
        tables.append(own_edit)
        weights.append(choice.original_weight)
    for e, w in zip(entries, choice.source_weights(), strict=True):
        if w <= 0.0:
            continue
        other = e.load()
        if measured.format == "merl" and other.format != "merl":
            other = to_merl(other)
        check_same_sampling(measured, other, ("the edited material", f"library material "
                                                                    f"{e.name!r}"))
        f = e.fit(model)
        tau = f.error if f.metric == "log" else None
        tables.append(EditSession(other, model, f.params, prepare=False, transfer=transfer,
                                  fit_error=tau).apply(params, blend))
        weights.append(w)
        del other
    total = sum(weights)
    return blend_tables(tables, [w / total for w in weights])


def edit_nearest(library, model: str, target_params: Mapping, k: int = 1,
                 blend: float | str = 0.0):
    """A measured file made through the library alone (``usdbrdf db edit``, method 4b without
    an original): the edit applied to the nearest library material(s) instead of stretching
    one far from its measurement.

    Parameters
    ----------
    library : a :class:`brdf_usd.usd.library.Library`.
    model : model whose fits are compared and edited.
    target_params : the edited parameters ``p_e`` (those not given keep each chosen material's
        fitted values; they are compared at the library median).
    k : 1 (the nearest material) or 2 (the two nearest, inverse-distance weighted; a material
        at distance 0 is used alone).
    blend : large-edit blend of each edit.

    Returns
    -------
    ``edit(m_f, fit_f, p_e)`` for the nearest ``f``, or the weighted average of two such edits
    (same format and sampling required, else :class:`~brdf_usd.errors.FormatError` naming
    both).
    """
    from ..edit import edit
    from ..edit.interpolate import blend_tables, check_same_sampling
    from ..errors import ParameterValueError

    if k not in (1, 2):
        raise ParameterValueError(f"k {k!r}: must be 1 or 2")
    near = library.nearest(model, target_params, k=k)
    entries = [library.entry(n) for n, _ in near]
    tables = [e.load() for e in entries]
    if len(tables) == 2:
        check_same_sampling(tables[0], tables[1], (f"material {near[0][0]!r}",
                                                   f"material {near[1][0]!r}"))
    results = [edit(m, e.fit(model).to_fit(), target_params, blend)
               for e, m in zip(entries, tables, strict=True)]
    dists = [d for _, d in near]
    if len(results) == 1 or dists[0] == 0.0:
        return results[0]
    inv = [1.0 / d for d in dists]
    return blend_tables(results, [w / sum(inv) for w in inv])
