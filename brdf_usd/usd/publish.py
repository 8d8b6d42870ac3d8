"""Publish a stage as a new immutable version: collect -> validate -> plan -> extract ->
previews -> integrate (the Pyblish stages).

- **collect**: every measured material with its current fit, its edit (deltas) and the edited
  parameters; a ``recipe`` hash of everything the published table depends on, and the
  publish's ``fingerprint`` (every recipe, the GGX fits the fallbacks use, the preview
  settings and :data:`~brdf_usd.render.previews.PREVIEW_VERSION`).
- **validate**: schema, files and hashes, parameter bounds, the plausibility verdict of the
  edited table itself (:func:`brdf_usd.physics.verdict`), a writable output folder and edits
  layer. Any problem raises :class:`ValidationError` listing all of them, before anything is
  written. The edited table the verdict judged is kept for extract (up to
  :data:`STASH_BYTES`), so a table is read and edited once per publish.
- **plan** (under the lock): when the version the stage points at, or the latest one, was made
  from the same fingerprint (without previews: from the same content, previews or not),
  nothing is made (the stage is pointed at it); otherwise a hidden staging folder is made for
  the next version (:mod:`.versions`).
- **extract**: each edited table in its source format, content-addressed
  ``<material>.<sha256[:16]>.<ext>``, and a MaterialX sidecar ``<material>.<sha256[:16]>.mtlx``
  that passes MaterialX's validate. A table whose recipe is the latest version's is hard-linked
  from it (verified by its hash) instead of recomputed. Unedited materials publish their
  measured file as it is (referenced, not copied).
- **previews**: one per material, keyed by the table's sha256, the material name and
  ``PREVIEW_VERSION`` (:func:`preview_key`; the renderer's defaults are used), rendered once
  into ``.cache/previews/<key>/`` of the output folder and hard-linked into each version.
- **integrate**: writes the version's layer ``publish.usda`` (``brdf:published:file`` +
  ``sha256`` + ``mtlx``, the measured shader on ``outputs:usdbrdf:surface``, a
  ``UsdPreviewSurface``, an OpenPBR surface, the preview link and provenance), its
  ``manifest.json``, renames the version into place read-only, and points the edits layer's one
  version sublayer at it; then checks that every dependency of the stage resolves.

:func:`publish` runs these under the stage's publish lock. A failure, or a kill, leaves at most
a staging folder, removed by the next publish; finished versions are never written again.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import BrdfUsdError, OutputError, ParameterValueError, ValidationError, choices
from ..files import atomic_write, sha256_bytes, sha256_file
from . import author as A
from . import fallbacks as F
from . import schema as S
from . import versions as V
from .lock import DEFAULT_WAIT, stage_lock
from .previews import link_preview
from .stage import MeasuredMaterial, open_stage, select_materials

#: Leftover temporary files of :func:`brdf_usd.files.atomic_write` for published names.
_TMP = re.compile(r"^\..+\.[0-9a-f]{16}\.[A-Za-z0-9]+\..+\.tmp$")
HASH_CHARS = 16
#: Bytes of edited tables validate may keep in memory for extract (beyond: recomputed).
STASH_BYTES = 512 * 2**20

_stash_lock = threading.Lock()
_stashed = [0]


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
    from .. import __version__

    data = {"sha256": item.sha256, "model": item.model, "fit": item.fit_params,
            "params": item.params, "blend": item.blend, "transfer": item.transfer,
            "fit_error": item.fit_error, "version": __version__,
            "format": item.material.format}
    if item.choice is not None:  # absent for plain edits: their recipes stay as they were
        data["choice"] = item.choice.to_dict()
    return sha256_bytes(json.dumps(data, sort_keys=True, default=list).encode())


def collect_item(material: MeasuredMaterial) -> Item:
    """An :class:`Item` for one material; problems are recorded, not raised."""
    from .ops import edit_choice, format_problem, log_error, resolve_edit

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
    from ..render.previews import PREVIEW_VERSION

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


# -- validate ------------------------------------------------------------------------------


def _nbytes(measured) -> int:
    return sum(int(v.nbytes) for v in vars(measured).values() if hasattr(v, "nbytes"))


def _stash(item: Item, edited, *, counted: bool = True) -> None:
    """Keep ``edited`` on the item (counted against :data:`STASH_BYTES` unless told not)."""
    size = _nbytes(edited) if counted else 0
    with _stash_lock:
        if _stashed[0] + size <= STASH_BYTES:
            _stashed[0] += size
            item._edited, item._stash_size = edited, size


def _unstash(item: Item):
    """The edited table kept on the item (None when none), no longer kept."""
    edited, item._edited = item._edited, None
    with _stash_lock:
        _stashed[0] -= item._stash_size
    item._stash_size = 0
    return edited


def validate_item(item: Item) -> list[str]:
    """Problems of one item (bounds, hashes and files come from collect; the plausibility
    verdict of the edited table here, skipped for a recipe that was published before, since it
    passed then). The judged table is kept on the item for extract."""
    problems = list(item.problems)
    published = A.provenance(item.material.prim, "published").get("recipe") if item.recipe else None
    if not problems and item.edited and published != item.recipe:
        # (the same recipe passed this check when it was published: it is deterministic)
        from ..measured import load
        from .ops import edit_verdict

        measured = load(item.material.require_file())
        edited, report = edit_verdict(measured, item.model, item.fit_params, item.fit_error,
                                      item.params, item.blend, item.transfer, item.choice)
        problems.extend(f"{item.path}: the edited measurement: {m}" for m in report.messages)
        if not report.messages:
            _stash(item, edited)
    return problems


def check_output(out: Path) -> list[str]:
    """Problems writing into the output folder, tried for real (a temporary file is made and
    removed in it, or in its nearest existing parent when it does not exist yet)."""
    probe = out
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        return [f"{out}: cannot create the output folder ({probe} is not a folder)"]
    try:
        fd, tmp = tempfile.mkstemp(prefix=".usdbrdf-write-test.", dir=probe)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        what = "output folder" if probe == out else f"folder {probe} above the output folder"
        return [f"{out}: the {what} is not writable ({exc.strerror})"]
    return []


def check_context(ctx: Context) -> list[str]:
    """Problems of the publish as a whole: the output folder, the edits layer."""
    problems = check_output(ctx.out)
    if not problems:
        try:  # the edits layer too, or the pointer could not be written after the version
            A.check_writable(ctx.stage)
        except BrdfUsdError as exc:
            problems = [str(exc)]
    return problems


def validate(ctx: Context) -> None:
    """Raise :class:`ValidationError` listing every problem; nothing has been written."""
    t0 = time.perf_counter()
    # two items at a time, as extract: one's reading and serial parts overlap the other's passes
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="usdbrdf-validate") as pool:
        problems = [p for found in pool.map(validate_item, ctx.items) for p in found]
    if not problems:
        problems = check_context(ctx)
    ctx.seconds["validate"] = time.perf_counter() - t0
    if problems:
        release(ctx)
        raise ValidationError(
            f"{ctx.stage_path}: publish stopped before writing anything: " + "; ".join(problems))


def release(ctx: Context) -> None:
    """Drop the edited tables validate kept (a publish that stops early)."""
    for item in ctx.items:
        _unstash(item)


# -- plan (under the lock) -----------------------------------------------------------------


def _intact(version: V.Version) -> dict | None:
    """A version's manifest when its files are all there with their sizes, else None."""
    try:
        manifest = V.read_manifest(version)
    except OutputError:
        return None
    return manifest if not V.check_files(version, manifest, hashes=False) else None


def _previews_possible() -> bool:
    from ..render.context import egl_status

    return bool(egl_status()[0])


def plan(ctx: Context) -> bool:
    """Decide what this publish makes (call under the lock); True when a new version is
    needed (a staging folder is then ready in ``ctx.staging``), False when the version the
    stage points at, or the latest, was made from the same inputs (``ctx.version``)."""
    clean_partial(ctx.out)
    V.clean_staging(ctx.out)
    found = V.list_versions(ctx.out)
    layer = A.find_edits_layer(ctx.stage)
    pointed = V.pointed_version(layer, ctx.out) if layer is not None else None
    candidates = [v for v in found if v.number == pointed] + found[-1:]
    for version in candidates:
        manifest = _intact(version)
        if manifest is None:
            continue
        if version == found[-1]:
            ctx.latest = (version, manifest)
        if ctx.with_previews:
            if manifest.get("fingerprint") != ctx.fingerprint:
                continue
            if not manifest.get("previews") and _previews_possible():
                continue  # made where no OpenGL context could be made; now one can
        elif manifest.get("content") != ctx.content:
            continue  # (without previews, any version of the same content will do)
        ctx.version, ctx.manifest = version, manifest
        _fill_from(ctx, version, manifest)
        release(ctx)
        return False
    if found and ctx.latest is None:
        with contextlib.suppress(OutputError):  # a damaged latest still lends its tables
            ctx.latest = (found[-1], V.read_manifest(found[-1]))
    ctx.number = (found[-1].number if found else 0) + 1
    ctx.staging = V.staging_folder(ctx.out, ctx.number)
    ctx.new_version = True
    return True


def _fill_from(ctx: Context, version: V.Version, manifest: dict) -> None:
    """Item files from an existing version's manifest."""
    entries = {m.get("material"): m for m in manifest["materials"] if isinstance(m, dict)}
    for item in ctx.items:
        m = entries.get(item.path, {})
        item.table = _resolve(version.folder, m.get("table"))
        item.table_sha256 = str(m.get("table_sha256") or "")
        item.mtlx = _resolve(version.folder, m.get("mtlx"))
        item.preview = _resolve(version.folder, m.get("preview"))
        item.reused = True
    ctx.previews_made = bool(manifest.get("previews"))


def _resolve(folder: Path, name) -> Path | None:
    return (folder / name).resolve() if isinstance(name, str) and name else None


def discard(ctx: Context) -> None:
    """Remove the staging folder of a publish that failed."""
    release(ctx)
    if ctx.staging is not None:
        V.remove_tree(ctx.staging)
        ctx.staging = None


# -- extract -------------------------------------------------------------------------------


def _write_addressed(out: Path, stem: str, ext: str, data: bytes, item: Item) -> tuple[Path, str]:
    sha = sha256_bytes(data)
    path = out / f"{stem}.{sha[:HASH_CHARS]}{ext}"
    if not (path.is_file() and path.stat().st_size == len(data)):
        with atomic_write(path) as f:
            f.write(data)
    item.written.append(path)
    item.hashes[path.name] = sha
    return path, sha


def _previous(item: Item, latest: tuple | None, key: str = "table") -> tuple[Path | None, str]:
    """The latest version's table of this item (``key="rgl"``: its RGL form) when its recipe is
    the current one."""
    if latest is None or not item.edited:
        return None, ""
    version, manifest = latest
    for m in manifest["materials"]:
        if (isinstance(m, dict) and m.get("material") == item.path
                and m.get("recipe") == item.recipe and m.get("edited")):
            name = m.get(key)
            sha = str(m.get(f"{key}_sha256") or "")
            if isinstance(name, str) and "/" not in name and sha:
                return version.folder / name, sha
    return None, ""


def extract_item(item: Item, ctx: Context) -> None:
    """Write the item's edited table and its MaterialX sidecar into the staging folder."""
    from ..measured import load

    out = ctx.staging
    if item.edited:
        table, sha = _previous(item, ctx.latest)
        target = out / table.name if table is not None else None
        if table is not None and table.is_file():
            V.link_or_copy(table, target)
            if sha256_file(target) == sha:  # reused only once its content is verified
                item.table, item.table_sha256, item.reused = target, sha, True
                item.written.append(target)
                item.linked += 1
                item.hashes[target.name] = sha
                _unstash(item)
            else:
                target.unlink()
        if item.table is None:
            from .ops import edited_table

            edited = _unstash(item)
            if edited is None:
                measured = load(item.material.require_file())
                edited = edited_table(measured, item.model, item.fit_params, item.fit_error,
                                      item.params, item.blend, item.transfer, item.choice)
            ext = type(edited).extensions[0]
            item.table, item.table_sha256 = _write_addressed(
                out, item.name, ext, edited.to_bytes(), item)
            if ctx.with_previews:
                _stash(item, edited, counted=False)  # for the preview, freed right after
        if "rgl" in ctx.emit:
            _extract_rgl(item, ctx)
    else:
        item.table, item.table_sha256 = item.material.require_file(), item.sha256
    text = F.mtlx_document(item.name, F.openpbr_inputs(item.fallback()))
    ok, message = F.validate_mtlx(text)
    if not ok:  # a bug, not bad input: the document is built from checked parameters
        raise ValidationError(f"{item.path}: MaterialX fallback does not validate: {message}")
    item.mtlx, _ = _write_addressed(out, item.name, ".mtlx", text.encode(), item)


def _reuse(item: Item, ctx: Context, key: str) -> Path | None:
    """Hard-link the latest version's ``key`` file of this item into the staging folder when
    its recipe is the current one and its content verifies; None otherwise."""
    path, sha = _previous(item, ctx.latest, key)
    if path is None or not path.is_file():
        return None
    target = ctx.staging / path.name
    V.link_or_copy(path, target)
    if sha256_file(target) != sha:
        target.unlink()
        return None
    item.written.append(target)
    item.linked += 1
    item.hashes[target.name] = sha
    return target


def _extract_rgl(item: Item, ctx: Context) -> None:
    """The RGL form of the item's edited table: the table itself for an RGL source, else the
    edited table written as an RGL tensor file (its own adaptive parameterisation,
    :func:`brdf_usd.measured.rgl.writer.resample`)."""
    from ..measured import load
    from ..measured.rgl.writer import resample

    if item.table is not None and item.table.suffix == ".bsdf":
        item.rgl = item.table
        return
    item.rgl = _reuse(item, ctx, "rgl")
    if item.rgl is None:
        edited = item._edited if item._edited is not None else load(item.table)
        item.rgl, _ = _write_addressed(ctx.staging, item.name, ".bsdf",
                                       resample(edited).to_bytes(), item)


def clean_partial(out: Path) -> list[Path]:
    """Remove leftover temporary files of killed publishes from the output folder."""
    removed = []
    if out.is_dir():
        for p in out.iterdir():
            if _TMP.match(p.name):
                with contextlib.suppress(OSError):
                    p.unlink()
                    removed.append(p)
    return removed


def extract(ctx: Context) -> None:
    t0 = time.perf_counter()
    # Two items at a time: one item's hashing and writing (which release the GIL) overlap the
    # next one's edit; the edit kernels serialise their own parallel passes.
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="usdbrdf-extract") as pool:
        for _ in pool.map(lambda item: extract_item(item, ctx), ctx.items):
            pass
    ctx.seconds["extract"] = time.perf_counter() - t0


# -- previews ------------------------------------------------------------------------------


def preview_key(item: Item) -> str:
    """What a material's preview depends on: its table's sha256, its name (in the image's
    metadata) and the preview settings; the renderer's defaults stand behind
    ``PREVIEW_VERSION``."""
    data = {"table": item.table_sha256, "name": item.name, "settings": preview_settings(True)}
    return sha256_bytes(json.dumps(data, sort_keys=True).encode())[:32]


def _cached(folder: Path) -> Path | None:
    pngs = sorted(folder.glob("*.png")) if folder.is_dir() else []
    if len(pngs) == 1 and pngs[0].with_suffix(".exr").is_file():
        return pngs[0]
    return None


def preview_item(item: Item, ctx: Context) -> None:
    """The item's preview into the staging folder: from the cache when its key was rendered
    before, else rendered into the cache first (raises RenderError without OpenGL)."""
    from ..render.previews import write_material_preview

    item.preview_key = preview_key(item)
    folder = ctx.out / V.CACHE_DIR / "previews" / item.preview_key
    folder.parent.mkdir(parents=True, exist_ok=True)
    png = _cached(folder)
    if png is None:
        from ..measured import load

        measured = _unstash(item)
        if measured is None:
            measured = load(item.table)  # the one read of a table that is not in memory
        tmp = Path(tempfile.mkdtemp(prefix=f".{item.preview_key}.", dir=folder.parent))
        try:
            write_material_preview(measured, tmp, item.name)
            with contextlib.suppress(OSError):  # another publisher may have made it first
                os.rename(tmp, folder)
        finally:
            if tmp.exists():
                V.remove_tree(tmp)
        png = _cached(folder)
        if png is None:
            raise OutputError(f"{folder}: the preview was not written")
        item.rendered = True
    for src in (png, png.with_suffix(".exr")):
        dst = ctx.staging / src.name
        if not dst.exists():
            V.link_or_copy(src, dst)
            item.linked += 0 if item.rendered else 1
        item.written.append(dst)
    item.preview = ctx.staging / png.name


def previews(ctx: Context) -> bool:
    """A preview per material (see :func:`preview_item`); does nothing (and returns False)
    when no OpenGL context can be made."""
    from ..errors import RenderError

    t0 = time.perf_counter()
    try:
        for item in ctx.items:
            preview_item(item, ctx)
        ctx.previews_made = True
    except RenderError:
        for item in ctx.items:
            item.preview = None
            _unstash(item)
        ctx.previews_made = False
    ctx.seconds["previews"] = time.perf_counter() - t0
    return ctx.previews_made


# -- integrate -----------------------------------------------------------------------------


def author_version_layer(path: Path, ctx: Context) -> None:
    """The version's layer: the published opinions of every material, on ``over`` prims (the
    layer holds nothing else, so it composes under the edits layer of the working stage)."""
    from pxr import Sdf, Usd

    layer = Sdf.Layer.CreateNew(str(path))
    if layer is None:
        raise OutputError(f"{path}: cannot create the version's layer")
    layer.documentation = (f"Published state of {ctx.stage_path.name} by brdf_usd "
                           f"({V.version_name(ctx.number)}); sublayered by the stage's edits "
                           "layer.")
    stage = Usd.Stage.Open(layer)
    for item in ctx.items:
        prim = stage.OverridePrim(item.path)
        table_asset = A.anchored(layer, item.table)
        prim.CreateAttribute(S.PUBLISHED_FILE, Sdf.ValueTypeNames.Asset).Set(
            Sdf.AssetPath(table_asset))
        prim.CreateAttribute(S.PUBLISHED_SHA, Sdf.ValueTypeNames.String).Set(item.table_sha256)
        prim.CreateAttribute(S.PUBLISHED_MTLX, Sdf.ValueTypeNames.Asset).Set(
            Sdf.AssetPath(A.anchored(layer, item.mtlx)))
        if item.rgl is not None:
            prim.CreateAttribute(S.PUBLISHED_RGL, Sdf.ValueTypeNames.Asset).Set(
                Sdf.AssetPath(A.anchored(layer, item.rgl)))
        F.author_measured_shader(prim, table_asset, item.material.format, S.RENDER_CONTEXT)
        fb = item.fallback()
        F.author_preview_surface(prim, fb)
        F.author_openpbr(prim, F.openpbr_inputs(fb))
        if item.preview is not None:
            link_preview(prim, A.anchored(layer, item.preview))
        A.set_provenance(prim, "published", {
            "recipe": item.recipe, "source_sha256": item.sha256,
            "table_sha256": item.table_sha256})
    V.over_ancestors(layer)
    if not layer.Save():
        raise OutputError(f"{path}: cannot save the version's layer")


def _manifest(ctx: Context, files: dict) -> dict:
    from .. import __version__

    def rel(p: Path | None) -> str | None:
        if p is None:
            return None
        return p.name if p.parent == ctx.staging else os.path.relpath(p, ctx.staging)

    return {
        "format": V.MANIFEST_FORMAT, "version": V.version_name(ctx.number),
        "created": V.now(), "tool": f"brdf_usd {__version__}", "stage": str(ctx.stage_path),
        "fingerprint": ctx.fingerprint, "content": ctx.content,
        "previews": ctx.previews_made,
        "inputs": {"materials": {i.path: i.inputs() for i in ctx.items},
                   "previews": preview_settings(ctx.with_previews)},
        "materials": [{"material": i.path, "name": i.name, "edited": i.edited,
                       "model": i.model, "recipe": i.recipe, "source_sha256": i.sha256,
                       "table": rel(i.table), "table_sha256": i.table_sha256,
                       "mtlx": rel(i.mtlx), "rgl": rel(i.rgl),
                       "rgl_sha256": i.hashes.get(i.rgl.name) if i.rgl else None,
                       "preview": rel(i.preview),
                       "preview_key": i.preview_key or None} for i in ctx.items],
        "files": files,
    }


def integrate(ctx: Context) -> None:
    """Finish the version (layer, manifest, rename, read-only), point the stage at it, and
    check that every dependency of the stage resolves."""
    from pxr import UsdUtils

    t0 = time.perf_counter()
    if ctx.staging is not None:
        layer_path = ctx.staging / V.LAYER_NAME
        author_version_layer(layer_path, ctx)
        known = {name: sha for i in ctx.items for name, sha in i.hashes.items()}
        files = {p.name: V.file_entry(p, known.get(p.name))
                 for p in sorted(ctx.staging.iterdir()) if p.is_file()}
        ctx.manifest = _manifest(ctx, files)
        V.write_manifest(ctx.staging, ctx.manifest)
        ctx.version = V.finish(ctx.staging, ctx.out, ctx.number)
        ctx.staging = None
        for item in ctx.items:  # paths of the finished version
            for attr in ("table", "mtlx", "rgl", "preview"):
                p = getattr(item, attr)
                if p is not None and p.parent.name.endswith(".staging"):
                    setattr(item, attr, ctx.version.folder / p.name)
            item.written = [ctx.version.folder / p.name for p in item.written]
        ctx.written += [ctx.version.folder / n for n in (V.LAYER_NAME, V.MANIFEST_NAME)]
        ctx.written += [p for i in ctx.items for p in i.written]
    if ctx.version is not None:
        ctx.pointed = V.point_to(ctx.stage, ctx.version)
    _layers, _assets, unresolved = UsdUtils.ComputeAllDependencies(
        ctx.stage.GetRootLayer().realPath)
    ctx.unresolved = [str(u) for u in unresolved]
    ctx.seconds["integrate"] = time.perf_counter() - t0


def representations(ctx: Context, item: Item) -> list[dict]:
    """The item's published files as pipelines list them (OpenPype/AYON style): ``name``,
    ``ext``, ``files``, ``stagingDir``, plus ``path`` and ``sha256``."""
    files = (ctx.manifest or {}).get("files", {})
    exr = item.preview.with_suffix(".exr") if item.preview is not None else None
    out = []
    for name, path in (("table", item.table), ("mtlx", item.mtlx), ("rgl", item.rgl),
                       ("preview", item.preview), ("previewExr", exr)):
        if path is None:
            continue
        entry = files.get(path.name) if ctx.version and path.parent == ctx.version.folder \
            else None
        sha = entry["sha256"] if entry else (item.table_sha256 if name == "table"
                                             else sha256_file(path))
        out.append({"name": name, "ext": path.suffix.lstrip("."), "files": path.name,
                    "stagingDir": str(path.parent), "path": str(path), "sha256": sha})
    return out


# -- the whole run -------------------------------------------------------------------------


def report(ctx: Context) -> PublishReport:
    written = list(dict.fromkeys(str(p) for p in ctx.written))
    return PublishReport(
        stage=str(ctx.stage_path), out=str(ctx.out),
        materials=[i.to_dict() for i in ctx.items],
        written=written if ctx.new_version else [],
        unresolved=list(ctx.unresolved),
        seconds={k: round(v, 4) for k, v in ctx.seconds.items()},
        version=ctx.version.name if ctx.version else "",
        version_dir=str(ctx.version.folder) if ctx.version else "",
        new_version=ctx.new_version, pointed=ctx.pointed,
        previews_rendered=sum(i.rendered for i in ctx.items),
        reused_files=sum(i.linked for i in ctx.items) if ctx.new_version else 0,
    )


def publish(stage_path: str | os.PathLike, out: str | os.PathLike | None = None, *,
            wait: float = DEFAULT_WAIT, with_previews: bool = True,
            emit: tuple[str, ...] = ()) -> PublishReport:
    """Publish a stage as a new version (collect, validate, plan, extract, previews, integrate)
    under its lock; an unchanged stage makes no version.

    Parameters
    ----------
    stage_path : the stage (its root layer gains the edits layer as a sublayer if missing).
    out : the folder of the versions (default ``published/`` beside the stage).
    wait : seconds to wait for another publish of the same stage before
        :class:`~brdf_usd.errors.PublishLockedError`.
    with_previews : render (or reuse) a preview per material when OpenGL is available.
    emit : extra forms of each edited table (:data:`EMIT_FORMATS`): ``("rgl",)`` adds an RGL
        tensor file beside a MERL table (an RGL source's table is one already), authored as
        ``brdf:published:rgl``.
    """
    t0 = time.perf_counter()
    stage_path = Path(stage_path)
    open_stage(stage_path)  # a missing stage is a StageError before any lock file is made
    with stage_lock(stage_path, wait):
        ctx = collect(stage_path, out, with_previews=with_previews, emit=emit)
        validate(ctx)
        try:
            if plan(ctx):
                extract(ctx)
                if with_previews:
                    previews(ctx)
            integrate(ctx)
        except BaseException:
            discard(ctx)
            raise
    ctx.seconds["total"] = time.perf_counter() - t0
    return report(ctx)


# -- versions of a stage -------------------------------------------------------------------


def _pointed(stage_path: Path, out: Path) -> int | None:
    stage = open_stage(stage_path)
    layer = A.find_edits_layer(stage)
    return V.pointed_version(layer, out) if layer is not None else None


def list_published(stage_path: str | os.PathLike, out: str | os.PathLike | None = None, *,
                   verify: bool = True) -> list[dict]:
    """The stage's published versions, oldest first: version, date, materials, files, whether
    the manifest is readable and every file matches it (sha256 when ``verify``), and whether the
    stage points at it. Raises :class:`OutputError` when there is none."""
    stage_path = Path(stage_path)
    out = Path(out).resolve() if out is not None else default_out(stage_path)
    found = V.list_versions(out)
    if not found:
        raise OutputError(f"{stage_path}: no published versions in {out}; run `usdbrdf "
                          "publish` first")
    pointed = _pointed(stage_path, out)
    rows = []
    for version in found:
        row = {"version": version.name, "folder": str(version.folder),
               "current": version.number == pointed, "created": None, "materials": None,
               "files": None, "ok": False, "problems": []}
        try:
            manifest = V.read_manifest(version)
        except OutputError as exc:
            row["problems"] = [str(exc)]
        else:
            row.update(created=manifest.get("created"), materials=len(manifest["materials"]),
                       files=len(manifest["files"]))
            row["problems"] = V.check_files(version, manifest, hashes=verify)
            row["ok"] = not row["problems"]
        rows.append(row)
    return rows


def prune(stage_path: str | os.PathLike, keep: int, out: str | os.PathLike | None = None, *,
          wait: float = DEFAULT_WAIT) -> list[str]:
    """Remove the versions older than the last ``keep`` (never the one the stage points at),
    under the stage's lock; return the removed folders."""
    from ..errors import ParameterValueError

    if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
        raise ParameterValueError(f"--prune {keep!r}: the number of versions to keep must be a "
                                  "whole number >= 1")
    stage_path = Path(stage_path)
    out = Path(out).resolve() if out is not None else default_out(stage_path)
    open_stage(stage_path)
    with stage_lock(stage_path, wait):
        found = V.list_versions(out)
        if not found:
            raise OutputError(f"{stage_path}: no published versions in {out}; nothing to prune")
        pointed = _pointed(stage_path, out)
        removed = []
        for version in found[:-keep]:
            if version.number != pointed:
                V.discard_version(version)
                removed.append(str(version.folder))
        if removed:
            _prune_previews(out)
    return removed


def _prune_previews(out: Path) -> None:
    """Remove cached previews no remaining version uses (kept all when a manifest of the
    remaining versions cannot be read: its keys are unknown)."""
    keys = set()
    for version in V.list_versions(out):
        try:
            manifest = V.read_manifest(version)
        except OutputError:
            return
        keys |= {m.get("preview_key") for m in manifest["materials"] if isinstance(m, dict)}
    cache = out / V.CACHE_DIR / "previews"
    if cache.is_dir():
        for folder in cache.iterdir():
            if folder.is_dir() and folder.name not in keys and not folder.name.startswith("."):
                V.remove_tree(folder)


def current_version(stage_path: str | os.PathLike) -> dict | None:
    """The version the stage's edits layer points at: ``{"version", "folder", "layer",
    "versions"}`` (how many the folder holds), or None when it points at none."""
    stage = open_stage(stage_path)
    layer = A.find_edits_layer(stage)
    i = V.pointer_index(layer) if layer is not None else None
    if i is None:
        return None
    path = (Path(layer.realPath).parent / layer.subLayerPaths[i]).resolve()
    return {"version": path.parent.name, "folder": str(path.parent), "layer": str(path),
            "exists": path.is_file(),
            "versions": len(V.list_versions(path.parent.parent))}
