"""Fit, edit and describe the measured materials of a stage (the work behind ``usdbrdf``).

- :func:`fit_stage`: fit each measured material; a fit is reused while its ``sha256`` and the
  recorded ``brdf:measured:sha256`` still match the file's content (refit on change or with
  ``force``).
- :func:`edit_stage`: store an edit as deltas against the current fit in ``BrdfEditAPI``
  (edited parameters = fit + delta, so a refit after a re-measurement keeps the intent).
- :func:`reset_edit`: remove an edit, or some of its deltas.
- :func:`describe_stage` / :func:`validate_stage` / :func:`material_verdict`: what ``inspect``
  and ``validate`` report and the publish gate judges.

Each operation opens the stage once (under its publish lock when it writes), reads the
materials through :mod:`.stage`, :mod:`.read` (the current fit, the resolved edit) and
:mod:`.author`, and writes the edits layer once; nothing below calls back into this module.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field

from ..edit.transfer import DEFAULT_TRANSFER, TRANSFERS, check_transfer
from ..errors import AttributeTypeError, BrdfUsdError, ParameterValueError, StageError, choices
from ..models.base import Value
from . import author as A
from . import schema as S
from .lock import stage_lock
from .read import DEFAULT_MODEL, current_fit, log_error, resolve_edit
from .stage import (
    MeasuredMaterial,
    attr_value,
    authoring_layer,
    check_stage_file,
    file_stat,
    open_stage,
    select_materials,
)


def format_problem(material: MeasuredMaterial) -> str | None:
    """What is wrong with ``brdf:measured:format``: not a known format, or not the format of
    the file's content (``None`` when it is right)."""
    from ..files import open_regular
    from ..measured import FORMATS

    where = authoring_layer(material.prim.GetAttribute(S.MEASURED_FORMAT)) or "fallback"
    if material.format not in FORMATS:
        return (f"{material.path}: {S.MEASURED_FORMAT} {material.format!r} (authored in "
                f"{where}) is not one of {choices(FORMATS)}")
    f, _ = open_regular(material.require_file())
    with f:
        head = f.read(64)
    if FORMATS[material.format].sniff(head):
        return None
    actual = next((n for n, c in FORMATS.items() if c.sniff(head)), None)
    return (f"{material.path}: {S.MEASURED_FORMAT} is {material.format!r} (authored in {where}) "
            f"but {material.file} is " + (f"a {actual!r} file" if actual else
                                          f"not a {material.format!r} file")
            + f"; valid formats: {choices(FORMATS)}")


def published_problem(material: MeasuredMaterial) -> str | None:
    """What is wrong with the published table: it does not resolve, or its content no longer
    matches ``brdf:published:sha256`` (``None`` when unpublished or intact)."""
    from ..files import sha256_file

    table = attr_value(material.prim, S.PUBLISHED_FILE, "asset")
    if table is None or not table.path:
        return None
    recorded = str(attr_value(material.prim, S.PUBLISHED_SHA, "text") or "")
    if not table.resolvedPath:
        return (f"{material.path}: published table {table.path!r} does not resolve; run "
                "`usdbrdf publish` to regenerate it")
    sha = sha256_file(table.resolvedPath)
    if sha != recorded:
        return (f"{material.path}: published table {table.resolvedPath} does not match "
                f"{S.PUBLISHED_SHA} ({sha[:12]} != {recorded[:12] or 'none'}); run "
                "`usdbrdf publish` to regenerate it")
    return None


def _load(material: MeasuredMaterial):
    from ..measured import load

    return load(material.require_file())


# -- fit -------------------------------------------------------------------------------------


@dataclass
class FitRecord:
    material: str
    model: str
    reused: bool
    fit: A.StageFit

    def to_dict(self) -> dict:
        return {"material": self.material, "model": self.model, "reused": self.reused,
                **self.fit.to_dict()}


def fit_stage(stage_path: str | os.PathLike, models: list[str] | tuple[str, ...] = (DEFAULT_MODEL,),
              metric: str = "log", *, force: bool = False,
              material: str | None = None) -> list[FitRecord]:
    """Fit every measured material (or one) of a stage and author the fits in the edits layer.

    Runs under the stage's publish lock, so a concurrent publish or edit never loses it.
    """
    from dataclasses import replace

    from .._progress import progress
    from ..fit import METRICS, fit

    models = list(models) or [DEFAULT_MODEL]
    A.check_models(models, str(stage_path))
    if metric not in METRICS:
        raise ParameterValueError(f"unknown metric {metric!r}; valid metrics: {choices(METRICS)}")
    check_stage_file(stage_path)  # a missing stage is a StageError before any lock file is made
    with stage_lock(stage_path):  # no publish or edit of this stage meanwhile
        stage = open_stage(stage_path)
        materials = select_materials(stage, material)
        records = []
        todo = []
        for m in materials:
            sha = m.sha256()
            fits = A.read_fits(m.prim)
            for model in models:
                f = fits.get(model)
                if (not force and f is not None and f.sha256 == sha and f.metric == metric
                        and m.recorded_sha256 == sha):
                    records.append(FitRecord(m.path, model, True, f))
                else:
                    todo.append((m, sha, model))
        if todo:
            # Everything that can fail on bad input (an unwritable edits layer, a malformed
            # measured file) fails before the root layer gains its edits sublayer.
            A.check_writable(stage)
            # One table at a time: each is loaded, fitted with every model it needs and let go
            # before the next, so memory stays at one table whatever the stage holds.
            results = []
            by_material: dict[str, list] = {}
            for m, sha, model in todo:
                by_material.setdefault(m.path, []).append((m, sha, model))
            for jobs in progress(list(by_material.values()), desc="fitting materials"):
                measured = _load(jobs[0][0])
                for m, sha, model in jobs:
                    results.append((m, sha, model, replace(fit(measured, model=model,
                                                               metric=metric),
                                                           measured_sha256=sha)))
                del measured
            with A.editing(stage):
                for m, sha, model, result in results:
                    A.write_measured_sha(m.prim, sha, file_stat(m.require_file()))
                    A.write_fit(m.prim, result, sha)
                    records.append(FitRecord(m.path, model, False, A.read_fit(m.prim, model)))
    order = {m.path: i for i, m in enumerate(materials)}
    records.sort(key=lambda r: (order[r.material], models.index(r.model)))
    return records


# -- edit ------------------------------------------------------------------------------------


def edit_choice(material: MeasuredMaterial, model: str):
    """What else an edit is applied to, checked: the interpolation stored on the material
    (:class:`~brdf_usd.usd.interpolate.SourceChoice`), or the library materials of a large
    edit (:class:`~brdf_usd.usd.large_edit.LibraryChoice`); None for a plain edit. A missing
    library entry or one whose file changed is a :class:`~brdf_usd.errors.BrdfUsdError`
    naming it."""
    from .interpolate import read_sources
    from .large_edit import check_choice, read_choice

    choice = read_sources(material, model)
    if choice is None:
        choice = read_choice(material.prim)
        if choice is not None:
            check_choice(material.path, choice, model)
    return choice


def edited_table(measured, model: str, fit_params: Mapping, fit_error: float | None,
                 params: Mapping, blend: float | str, transfer: str, library=None,
                 session=None):
    """The edited measurement of a stage edit: what publish writes, validate and the publish
    gate judge (:func:`edit_verdict`), and the editor's verdict and check judge (the same
    :class:`~brdf_usd.edit.EditSession`, its transfer and the base fit's log-metric error). An
    RGL lobe edit has its samples re-placed for the edited lobe (:func:`brdf_usd.edit`).

    ``library``: what else the edit is applied to (:func:`edit_choice`: a large edit's library
    materials or an interpolation's other source); None for a plain edit. ``session``: an
    :class:`~brdf_usd.edit.EditSession` of ``measured`` with this model, fit, fit error and
    transfer to reuse (the editor's, whose caches make a plain edit one pass); None makes
    one."""
    from ..edit import EditSession

    choice = library
    own = None
    if choice is None and getattr(measured, "format", None) == "rgl":
        # brdf_usd.edit re-places the samples of an RGL lobe edit (a colour edit keeps them)
        from ..edit import edit

        fit = {"model": model, "params": dict(fit_params), "errors": {"log": fit_error}}
        own = edit(measured, fit, params, blend=blend, transfer=transfer)
    elif choice is None or choice.original_weight > 0:
        if session is None:
            session = EditSession(measured, model, fit_params, prepare=False,
                                  transfer=transfer, fit_error=fit_error)
        own = session.apply(params, blend)
    if choice is None:
        return own
    from .large_edit import library_edited_table

    entries = choice.entries(model, str(getattr(measured, "path", "") or "the edited material"))
    return library_edited_table(measured, model, own, params, blend, transfer, entries, choice)


def edit_verdict(measured, model: str, fit_params: Mapping, fit_error: float | None,
                 params: Mapping, blend: float | str, transfer: str, library=None):
    """(edited table, :func:`brdf_usd.physics.verdict` of it against ``measured``)."""
    from ..physics import verdict

    edited = edited_table(measured, model, fit_params, fit_error, params, blend, transfer,
                          library)
    return edited, verdict(edited, measured)


def material_verdict(stage_path: str | os.PathLike, material: str, blend=None):
    """:func:`brdf_usd.physics.verdict` of a stage material's edited table (of its measurement
    when it has no edit), as the publish gate judges it; ``blend`` (a number or ``"auto"``)
    in place of the stored one: what that blend would give."""
    from ..measured import load
    from ..physics import verdict

    stage = open_stage(stage_path)  # held: the prims live with it
    mat = select_materials(stage, material)[0]
    base, edit, params = resolve_edit(mat, mat.sha256())
    measured = load(mat.require_file())
    if edit is None:
        return verdict(measured)
    return edit_verdict(measured, edit.model, base.params, log_error(base), params,
                        edit.blend_value if blend is None else blend, edit.transfer,
                        edit_choice(mat, edit.model))[1]


@dataclass
class EditRecord:
    material: str
    model: str
    deltas: dict
    fit_params: dict
    edited_params: dict
    blend: float | str
    transfer: str = "auto"
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"material": self.material, "model": self.model, "deltas": self.deltas,
                "fit": self.fit_params, "edited": self.edited_params, "blend": self.blend,
                "transfer": self.transfer, **self.extra}


def edit_stage(stage_path: str | os.PathLike, material: str | None = None,
               model: str | None = None, sets: Mapping[str, Value] | None = None,
               hue: Mapping[str, float] | None = None,
               saturation: Mapping[str, float] | None = None,
               lightness: Mapping[str, float] | None = None,
               blend: str | float | None = None,
               transfer: str | None = None,
               library: str | os.PathLike | None = None) -> EditRecord:
    """Store an edit of one material as deltas against its current fit (in the edits layer).

    ``sets`` are absolute edited values (``0.2``, ``(0.9, 0.6, 0.2)``); ``hue``, ``saturation``
    and ``lightness`` are offsets of colour parameters against the fit (``60.0``), as
    :func:`brdf_usd.edit.edit_request` takes them. Deltas of parameters not named keep their
    stored values, so edits accumulate over calls; naming a parameter again replaces its delta
    (repeating a command changes nothing). ``blend``: a number in [0, 1] or ``"auto"``
    (:func:`brdf_usd.edit.check_blend`); None keeps the stored one. ``transfer``
    (:data:`brdf_usd.edit.transfer.TRANSFERS`) is stored with the deltas; None keeps the stored one
    (``"auto"`` for a new edit). ``library``: a library stage (``usdbrdf db build``) to make
    the edit through (:mod:`brdf_usd.usd.large_edit`: when the edited parameters are nearer
    a library material's fit than the original's, the transfer is applied to the two nearest,
    and that choice stored); without it, an edit is applied to its material alone (a stored
    choice is cleared). Runs under the stage's publish lock.
    """
    from ..edit import apply_deltas, check_blend, edit_request
    from ..models import MODELS
    from .interpolate import SOURCES
    from .large_edit import choose, read_choice, write_choice

    check_stage_file(stage_path)  # a missing stage is a StageError before any lock file is made
    lib = None
    if library is not None:
        from .library import Library

        lib = Library.open(library)  # not a library: refused before the stage is touched
    with stage_lock(stage_path):  # no publish or fit of this stage meanwhile
        stage = open_stage(stage_path)
        mat = _one_material(stage, stage_path, material)
        old = A.read_edit(mat.prim)
        if model is not None:
            A.check_models([model], mat.path)
        base = current_fit(mat, model or (old.model if old else None))
        m = MODELS[base.model]
        deltas = edit_request(
            m, base.params, set=sets, hue=hue, saturation=saturation, lightness=lightness,
            old_deltas=old.deltas if old is not None and old.model == base.model else None)
        blend_mode, blend_v = (old.blend_mode, old.blend) if old else ("fixed", 0.0)
        if blend is not None:
            blend_v = check_blend(blend)
            blend_mode, blend_v = ("auto", 0.0) if blend_v == "auto" else ("fixed", blend_v)
        try:
            edited = m.check(apply_deltas(m, base.params, deltas))
        except BrdfUsdError as exc:
            raise ParameterValueError(f"{mat.path}: {exc}") from None
        transfer = check_transfer(transfer) if transfer is not None else (
            old.transfer if old is not None and old.transfer in TRANSFERS else DEFAULT_TRANSFER)
        new = A.StageEdit(model=m.name, deltas=deltas, blend=blend_v, blend_mode=blend_mode,
                          base_metric=base.metric, base_sha256=base.sha256, transfer=transfer)
        choice = None
        if lib is not None:
            if mat.prim.GetRelationship(SOURCES):
                raise StageError(f"{mat.path}: an interpolated material cannot be edited "
                                 "through a library; edit it without --library")
            choice = choose(lib, m.name, edited, base.params, mat.format, base.sha256)
        try:
            stored = read_choice(mat.prim)
        except BrdfUsdError:  # a broken stored choice is replaced
            stored = False
        if new != old or choice != stored:
            with A.editing(stage) as layer:
                A.write_edit(mat.prim, new, base.params)
                write_choice(mat.prim, choice, layer)
    extra = {"library": choice.to_dict() if choice is not None else None} if lib else {}
    return EditRecord(mat.path, m.name, deltas, base.params, edited, new.blend_value, transfer,
                      extra)


def _one_material(stage, stage_path, material: str | None) -> MeasuredMaterial:
    """The material an edit or reset names; without ``material``, the stage's only one."""
    mats = select_materials(stage, material)
    if material is None and len(mats) > 1:
        raise StageError(
            f"{stage_path}: give --material; measured materials: {choices(m.path for m in mats)}"
        )
    return mats[0]


def reset_edit(stage_path: str | os.PathLike, material: str | None = None,
               names: tuple[str, ...] | list[str] = ()) -> EditRecord | None:
    """Remove a material's edit from the edits layer: all of it, or only the deltas of
    ``names`` (the others, the blend and the transfer stay). Returns the edit that remains,
    None when none does. A large edit's library choice goes with any reset (what remains
    applies to the material alone, as an edit without ``library``). An interpolated
    material's edit is its interpolation and is refused. Runs under the stage's publish lock;
    the asset's own layers are never written."""
    from ..edit import apply_deltas
    from ..errors import UnknownParameterError
    from ..models import MODELS
    from .interpolate import SOURCES
    from .large_edit import write_choice

    check_stage_file(stage_path)  # a missing stage is a StageError before any lock file is made
    with stage_lock(stage_path):
        stage = open_stage(stage_path)
        mat = _one_material(stage, stage_path, material)
        old = A.read_edit(mat.prim)
        if old is None:
            raise StageError(f"{mat.path}: has no edit to reset")
        if mat.prim.GetRelationship(SOURCES):
            raise StageError(f"{mat.path}: an interpolated material's edit is its "
                             "interpolation; re-run `usdbrdf interpolate` instead of --reset")
        unknown = [n for n in names if n not in old.deltas]
        if unknown:
            raise UnknownParameterError(
                f"{mat.path}: --reset {unknown[0]}: the edit has no such delta; its deltas: "
                f"{choices(old.deltas)}")
        keep = {k: v for k, v in old.deltas.items() if k not in names} if names else {}
        base = current_fit(mat, old.model) if keep else None
        with A.editing(stage) as layer:
            write_choice(mat.prim, None, layer)
            if keep:
                A.write_edit(mat.prim, A.StageEdit(**{**vars(old), "deltas": keep}),
                             base.params)
            else:
                A.remove_edit(mat.prim, layer)
        if A.read_edit(mat.prim) is not None and not keep:
            raise StageError(f"{mat.path}: its edit is also authored outside the edits layer "
                             f"({authoring_layer(mat.prim.GetAttribute(S.EDIT_MODEL))}); "
                             "remove it there")
    if not keep:
        return None
    m = MODELS[old.model]
    return EditRecord(mat.path, m.name, keep, base.params, apply_deltas(m, base.params, keep),
                      old.blend_value, old.transfer)


# -- inspect and validate ------------------------------------------------------------------


def describe_material(m: MeasuredMaterial) -> dict:
    """A JSON-ready description of one measured material."""
    out: dict = {
        "path": m.path, "file": m.asset, "resolved": str(m.file) if m.file else None,
        "format": m.format, "recorded_sha256": m.recorded_sha256 or None,
    }
    try:
        sha = m.sha256()
    except (OSError, StageError):
        sha = None
    out["sha256"] = sha
    out["fits"] = {k: {**f.to_dict(), "current": f.sha256 == sha}
                   for k, f in A.read_fits(m.prim).items()}
    edit = A.read_edit(m.prim)
    out["edit"] = edit.to_dict() if edit else None
    if edit is not None:
        try:
            _, _, params = resolve_edit(m, sha)
            out["edit"]["edited"] = params
        except BrdfUsdError as exc:
            out["edit"]["problem"] = str(exc)
    value = attr_value(m.prim, S.PUBLISHED_FILE, "asset")
    out["published"] = None
    if value is not None and value.path:
        out["published"] = {
            "file": value.path, "resolved": value.resolvedPath or None,
            "sha256": attr_value(m.prim, S.PUBLISHED_SHA, "text") or None,
        }
        mtlx = attr_value(m.prim, S.PUBLISHED_MTLX, "asset")
        if mtlx is not None and mtlx.path:
            out["published"]["mtlx"] = mtlx.path
    return out


def describe_stage(stage_path: str | os.PathLike) -> dict:
    stage = open_stage(stage_path)
    layer = A.find_edits_layer(stage)
    return {
        "stage": str(stage_path),
        "edits_layer": layer.realPath if layer is not None else None,
        "materials": [describe_material(m) for m in select_materials(stage, None)],
    }


def material_problems(m: MeasuredMaterial, *, plausibility: bool = True) -> list[str]:
    """Everything wrong with one material (schema, file, hashes, bounds, plausibility)."""
    problems = []
    if not m.asset:
        return [f"{m.path}: {S.MEASURED_FILE} is not set"]
    try:
        m.require_file()
        sha = m.sha256()
    except StageError as exc:
        return [str(exc)]
    try:
        problems += [p for p in (format_problem(m), published_problem(m)) if p]
    except AttributeTypeError:
        raise
    except BrdfUsdError as exc:
        problems.append(str(exc))
    if m.recorded_sha256 and m.recorded_sha256 != sha:
        problems.append(
            f"{m.path}: measured file {m.file} does not match {S.MEASURED_SHA} "
            f"({sha[:12]} != {m.recorded_sha256[:12]}); refit with `usdbrdf fit`")
    try:
        base, edit, params = resolve_edit(m, sha)
        choice = edit_choice(m, edit.model) if edit is not None else None
    except AttributeTypeError:
        raise  # a malformed stage, not a failed check: one error line, exit 2
    except BrdfUsdError as exc:
        problems.append(str(exc))
        return problems
    if edit is not None and plausibility:
        from ..measured import load

        _, report = edit_verdict(load(m.require_file()), edit.model, base.params,
                                 log_error(base), params, edit.blend_value, edit.transfer,
                                 choice)
        problems.extend(f"{m.path}: the edited measurement: {msg}" for msg in report.messages)
    del base
    return problems


def validate_stage(stage_path: str | os.PathLike) -> dict:
    """``{"ok": bool, "materials": {path: [problems]}}`` for every measured material."""
    stage = open_stage(stage_path)
    result = {m.path: material_problems(m) for m in select_materials(stage, None)}
    return {"stage": str(stage_path), "ok": not any(result.values()), "materials": result}
