"""Publish, collect: the measured materials of a stage as items, their recipes and the
publish's fingerprint (everything a version is made from)."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import BrdfUsdError, ParameterValueError, choices
from ...files import sha256_bytes
from .. import author as A
from .. import fallbacks as F
from .. import versions as V
from ..stage import MeasuredMaterial, open_stage, select_materials


@dataclass
class Item:
    """One measured material being published (a Pyblish instance names one by prim path)."""

    material: MeasuredMaterial
    sha256: str = ""
    model: str = ""
    fit_params: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    edited: bool = False
    blend: float | str = 0.0
    transfer: str = "auto"
    fit_error: float | None = None  # the base fit's log-metric error (the auto transfer's tau)
    deltas: dict = field(default_factory=dict)
    choice: object = None  # ops.edit_choice: a large edit's library materials, an interpolation
    ggx_params: dict | None = None
    recipe: str = ""
    problems: list[str] = field(default_factory=list)
    # filled by extract and previews
    table: Path | None = None
    table_sha256: str = ""
    mtlx: Path | None = None
    rgl: Path | None = None  # the RGL form (--emit rgl), edited materials only
    preview: Path | None = None
    preview_key: str = ""
    written: list[Path] = field(default_factory=list)
    reused: bool = False
    rendered: bool = False
    hashes: dict = field(default_factory=dict)  # file name in the version -> sha256
    linked: int = 0  # files hard-linked from an earlier version or the preview cache
    _edited: object = field(default=None, repr=False)  # validate's edited table, for extract
    _stash_size: int = 0

    @property
    def name(self) -> str:
        return self.material.name

    @property
    def path(self) -> str:
        return self.material.path

    def fallback(self) -> dict:
        return F.ggx_like(self.model, self.params, self.ggx_params)

    def inputs(self) -> dict:
        """What this material's published files are made from (part of the fingerprint)."""
        return {"recipe": self.recipe, "ggx": self.ggx_params}

    def to_dict(self) -> dict:
        return {
            "material": self.path, "model": self.model, "edited": self.edited,
            "params": self.params, "deltas": self.deltas, "blend": self.blend,
            "transfer": self.transfer,
            "file": str(self.table) if self.table else None, "sha256": self.table_sha256,
            "mtlx": str(self.mtlx) if self.mtlx else None,
            "rgl": str(self.rgl) if self.rgl else None,
            "preview": str(self.preview) if self.preview else None,
            "written": [str(p) for p in self.written], "reused": self.reused,
        }


@dataclass
class Context:
    """A publish of one stage (a Pyblish context carries one)."""

    stage_path: Path
    out: Path
    stage: object = None
    items: list[Item] = field(default_factory=list)
    with_previews: bool = True
    emit: tuple[str, ...] = ()  # extra forms of each edited table (EMIT_FORMATS)
    fingerprint: str = ""
    content: str = ""  # the fingerprint without the previews (what --no-previews compares)
    unresolved: list[str] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    # filled by plan and integrate
    latest: tuple | None = None  # (Version, manifest) of the latest intact version
    staging: Path | None = None
    number: int = 0
    version: V.Version | None = None
    manifest: dict | None = None  # of ctx.version
    new_version: bool = False
    pointed: bool = False  # the pointer was rewritten
    previews_made: bool = False
    written: list[Path] = field(default_factory=list)  # the files of the new version

    def item(self, prim_path: str) -> Item:
        return next(i for i in self.items if i.path == prim_path)


@dataclass
class PublishReport:
    """What a publish did: per material results, the files written, the version."""

    stage: str
    out: str
    materials: list[dict]
    written: list[str]
    unresolved: list[str]
    seconds: dict
    version: str = ""
    version_dir: str = ""
    new_version: bool = False
    pointed: bool = False
    previews_rendered: int = 0
    reused_files: int = 0

    @property
    def ok(self) -> bool:
        return not self.unresolved

    def to_dict(self) -> dict:
        return {"stage": self.stage, "out": self.out, "ok": self.ok,
                "version": self.version, "version_dir": self.version_dir,
                "new_version": self.new_version, "pointed": self.pointed,
                "materials": self.materials, "written": self.written,
                "previews_rendered": self.previews_rendered, "reused_files": self.reused_files,
                "unresolved": self.unresolved, "seconds": self.seconds}

    @classmethod
    def from_dict(cls, d: dict) -> PublishReport:
        names = cls.__dataclass_fields__
        return cls(**{k: v for k, v in d.items() if k in names})


def default_out(stage_path: str | os.PathLike) -> Path:
    """``published/`` beside the stage's root layer."""
    return Path(stage_path).resolve().parent / "published"


# -- collect -------------------------------------------------------------------------------


def _recipe(item: Item) -> str:
    from ... import __version__

    data = {"sha256": item.sha256, "model": item.model, "fit": item.fit_params,
            "params": item.params, "blend": item.blend, "transfer": item.transfer,
            "fit_error": item.fit_error, "version": __version__,
            "format": item.material.format}
    if item.choice is not None:  # absent for plain edits: their recipes stay as they were
        data["choice"] = item.choice.to_dict()
    return sha256_bytes(json.dumps(data, sort_keys=True, default=list).encode())


def collect_item(material: MeasuredMaterial) -> Item:
    """An :class:`Item` for one material; problems are recorded, not raised."""
    from ..ops import edit_choice, format_problem
    from ..read import log_error, resolve_edit

    item = Item(material)
    try:
        item.sha256 = material.sha256()
        problem = format_problem(material)
        if problem:
            item.problems.append(problem)
            return item
        base, edit, params = resolve_edit(material, item.sha256)
        item.choice = edit_choice(material, edit.model) if edit is not None else None
    except BrdfUsdError as exc:
        item.problems.append(str(exc))
        return item
    item.model = base.model
    item.fit_params = dict(base.params)
    item.edited = edit is not None and (params != base.params or edit.blend_value != 0.0)
    item.params = dict(params if edit is not None else base.params)
    if edit is not None:
        item.blend = edit.blend_value
        item.transfer = edit.transfer
        item.deltas = dict(edit.deltas)
    item.fit_error = log_error(base)
    if base.model != "ggx":
        ggx = A.read_fit(material.prim, "ggx")
        item.ggx_params = dict(ggx.params) if ggx and ggx.sha256 == item.sha256 else None
    item.recipe = _recipe(item)
    return item


def preview_settings(with_previews: bool) -> dict | None:
    """What previews depend on beyond each table: the renderer's version of the picture
    (its defaults are used, so a change of them bumps ``PREVIEW_VERSION``)."""
    if not with_previews:
        return None
    from ...render.previews import PREVIEW_VERSION

    return {"version": PREVIEW_VERSION}


#: Extra forms ``--emit`` can add beside each edited table in its source format.
EMIT_FORMATS = ("rgl",)


def check_emit(emit) -> tuple[str, ...]:
    """``emit`` as a sorted tuple of :data:`EMIT_FORMATS` (an unknown one is refused)."""
    out = tuple(sorted(set(emit or ())))
    for form in out:
        if form not in EMIT_FORMATS:
            raise ParameterValueError(f"--emit {form!r}: valid forms: {choices(EMIT_FORMATS)}")
    return out


def fingerprint(items: list[Item], with_previews: bool, emit: tuple[str, ...] = ()) -> str:
    """sha256 of everything a version is made from: per material its recipe and GGX fit, the
    preview settings, the extra forms emitted, the manifest format."""
    data = {"materials": {i.path: i.inputs() for i in items},
            "previews": preview_settings(with_previews), "format": V.MANIFEST_FORMAT}
    if emit:  # absent when none, so versions made before --emit existed still match
        data["emit"] = list(emit)
    return sha256_bytes(json.dumps(data, sort_keys=True, default=list).encode())


def collect(stage_path: str | os.PathLike, out: str | os.PathLike | None = None, *,
            with_previews: bool = True, emit: tuple[str, ...] = ()) -> Context:
    """Open the stage and collect every measured material."""
    emit = check_emit(emit)
    t0 = time.perf_counter()
    stage_path = Path(stage_path)
    stage = open_stage(stage_path)
    ctx = Context(stage_path=stage_path,
                  out=Path(out).resolve() if out is not None else default_out(stage_path),
                  stage=stage, with_previews=with_previews, emit=emit)
    ctx.items = [collect_item(m) for m in select_materials(stage, None)]
    ctx.fingerprint = fingerprint(ctx.items, with_previews, emit)
    ctx.content = fingerprint(ctx.items, False, emit)
    ctx.seconds["collect"] = time.perf_counter() - t0
    return ctx
