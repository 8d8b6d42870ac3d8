"""Publish a stage: collect -> validate -> extract -> integrate (the Pyblish stages).

- **collect**: every measured material with its current fit, its edit (deltas) and the edited
  parameters; a ``recipe`` hash of everything the published table depends on.
- **validate**: schema, files and hashes, parameter bounds, the plausibility verdict of the
  edited table itself (:func:`brdf_usd.physics.verdict`), a writable output folder. Any
  problem raises :class:`ValidationError` listing all of them, before anything is written.
- **extract**: regenerates each edited table in its source format, content-addressed
  ``<material>.<sha256[:16]>.<ext>`` in the output folder, written atomically (the source is
  never touched), and a sidecar MaterialX document ``<material>.<sha256[:16]>.mtlx`` that
  passes MaterialX's validate. A table whose recipe matches the last publish and whose file is
  still there is not recomputed; a file already present under its content address is not
  rewritten. Unedited materials publish their measured file as it is.
- **previews** (hook): when :func:`brdf_usd.render.previews.write_material_preview` exists, a
  preview image per material, linked with ``UsdMedia.AssetPreviewsAPI``.
- **integrate**: authors, in the edits layer, ``brdf:published:file`` + ``sha256`` +
  ``brdf:published:mtlx``, the measured shader's ``inputs:file`` on
  ``outputs:usdbrdf:surface``, a ``UsdPreviewSurface`` on ``outputs:surface`` and an OpenPBR
  surface on ``outputs:mtlx:surface``; the layer is saved only when something changed. It then
  checks that every dependency of the stage resolves (``UsdUtils.ComputeAllDependencies``).

:func:`publish` runs the four stages under the stage's publish lock. Leftover temporary files
of a publish that was killed mid-way are removed by the next one (under the lock); a killed
publish never leaves a partial file under a published name, since every file is renamed into
place only once complete.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import BrdfUsdError, ValidationError
from ..files import atomic_write, sha256_bytes, sha256_file
from . import author as A
from . import fallbacks as F
from . import schema as S
from .lock import DEFAULT_WAIT, stage_lock
from .previews import link_preview
from .stage import MeasuredMaterial, attr_value, open_stage, select_materials

#: Leftover temporary files of :func:`brdf_usd.files.atomic_write` for published names.
_TMP = re.compile(r"^\..+\.[0-9a-f]{16}\.[A-Za-z0-9]+\..+\.tmp$")
HASH_CHARS = 16


@dataclass
class Item:
    """One measured material being published (a Pyblish instance carries one)."""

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
    ggx_params: dict | None = None
    recipe: str = ""
    problems: list[str] = field(default_factory=list)
    # filled by extract
    table: Path | None = None
    table_sha256: str = ""
    mtlx: Path | None = None
    preview: Path | None = None
    written: list[Path] = field(default_factory=list)
    reused: bool = False

    @property
    def name(self) -> str:
        return self.material.name

    @property
    def path(self) -> str:
        return self.material.path

    def fallback(self) -> dict:
        return F.ggx_like(self.model, self.params, self.ggx_params)

    def to_dict(self) -> dict:
        return {
            "material": self.path, "model": self.model, "edited": self.edited,
            "params": self.params, "deltas": self.deltas, "blend": self.blend,
            "transfer": self.transfer,
            "file": str(self.table) if self.table else None, "sha256": self.table_sha256,
            "mtlx": str(self.mtlx) if self.mtlx else None,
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
    unresolved: list[str] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)


@dataclass
class PublishReport:
    """What a publish did: per material results, the files written, the output folder."""

    stage: str
    out: str
    materials: list[dict]
    written: list[str]
    unresolved: list[str]
    seconds: dict

    @property
    def ok(self) -> bool:
        return not self.unresolved

    def to_dict(self) -> dict:
        return {"stage": self.stage, "out": self.out, "ok": self.ok,
                "materials": self.materials, "written": self.written,
                "unresolved": self.unresolved, "seconds": self.seconds}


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
    return sha256_bytes(json.dumps(data, sort_keys=True, default=list).encode())


def collect_item(material: MeasuredMaterial) -> Item:
    """An :class:`Item` for one material; problems are recorded, not raised."""
    from .ops import format_problem, log_error, resolve_edit

    item = Item(material)
    try:
        item.sha256 = material.sha256()
        problem = format_problem(material)
        if problem:
            item.problems.append(problem)
            return item
        base, edit, params = resolve_edit(material, item.sha256)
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


def collect(stage_path: str | os.PathLike, out: str | os.PathLike | None = None) -> Context:
    """Open the stage and collect every measured material."""
    t0 = time.perf_counter()
    stage_path = Path(stage_path)
    stage = open_stage(stage_path)
    ctx = Context(stage_path=stage_path,
                  out=Path(out).resolve() if out is not None else default_out(stage_path),
                  stage=stage)
    ctx.items = [collect_item(m) for m in select_materials(stage, None)]
    ctx.seconds["collect"] = time.perf_counter() - t0
    return ctx


# -- validate ------------------------------------------------------------------------------


def validate_item(item: Item) -> list[str]:
    """Problems of one item (bounds, hashes and files come from collect; the plausibility
    verdict of the edited table here, skipped for a recipe that was published before, since it
    passed then)."""
    problems = list(item.problems)
    published = A.provenance(item.material.prim, "published").get("recipe") if item.recipe else None
    if not problems and item.edited and published != item.recipe:
        # (the same recipe passed this check when it was published: it is deterministic)
        from ..measured import load
        from .ops import edit_verdict

        measured = load(item.material.require_file())
        _, report = edit_verdict(measured, item.model, item.fit_params, item.fit_error,
                                 item.params, item.blend, item.transfer)
        problems.extend(f"{item.path}: the edited measurement: {m}" for m in report.messages)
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


def validate(ctx: Context) -> None:
    """Raise :class:`ValidationError` listing every problem; nothing has been written."""
    t0 = time.perf_counter()
    # two items at a time, as extract: one's reading and serial parts overlap the other's passes
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="usdbrdf-validate") as pool:
        problems = [p for found in pool.map(validate_item, ctx.items) for p in found]
    if not problems:
        problems = check_output(ctx.out)
    if not problems:
        try:  # the edits layer too, or integrate would fail after extract wrote the tables
            A.check_writable(ctx.stage)
        except BrdfUsdError as exc:
            problems = [str(exc)]
    ctx.seconds["validate"] = time.perf_counter() - t0
    if problems:
        raise ValidationError(
            f"{ctx.stage_path}: publish stopped before writing anything: " + "; ".join(problems))


# -- extract -------------------------------------------------------------------------------


def _write_addressed(out: Path, stem: str, ext: str, data: bytes, item: Item) -> tuple[Path, str]:
    sha = sha256_bytes(data)
    path = out / f"{stem}.{sha[:HASH_CHARS]}{ext}"
    if not (path.is_file() and path.stat().st_size == len(data) and sha256_file(path) == sha):
        with atomic_write(path) as f:
            f.write(data)
        item.written.append(path)
    return path, sha


def _previous(item: Item) -> tuple[Path | None, str]:
    """The table of the last publish when its recipe is the current one, else (None, "")."""
    prim = item.material.prim
    if A.provenance(prim, "published").get("recipe") != item.recipe:
        return None, ""
    table = attr_value(prim, S.PUBLISHED_FILE, "asset")
    if table is None or not table.resolvedPath:
        return None, ""
    return Path(table.resolvedPath), str(attr_value(prim, S.PUBLISHED_SHA, "text") or "")


def extract_item(item: Item, out: Path) -> None:
    """Write the item's edited table and its MaterialX sidecar (content-addressed, atomic)."""
    from ..measured import load

    if item.edited:
        table, sha = _previous(item)
        if (table is not None and table.parent == out and table.is_file() and sha
                and table.name.split(".")[-2] == sha[:HASH_CHARS]
                and sha256_file(table) == sha):  # reused only once its content is verified
            item.table, item.table_sha256, item.reused = table, sha, True
        else:
            from .ops import edited_table

            measured = load(item.material.require_file())
            edited = edited_table(measured, item.model, item.fit_params, item.fit_error,
                                  item.params, item.blend, item.transfer)
            ext = type(measured).extensions[0]
            item.table, item.table_sha256 = _write_addressed(
                out, item.name, ext, edited.to_bytes(), item)
    else:
        item.table, item.table_sha256 = item.material.require_file(), item.sha256
    text = F.mtlx_document(item.name, F.openpbr_inputs(item.fallback()))
    ok, message = F.validate_mtlx(text)
    if not ok:  # a bug, not bad input: the document is built from checked parameters
        raise ValidationError(f"{item.path}: MaterialX fallback does not validate: {message}")
    item.mtlx, _ = _write_addressed(out, item.name, ".mtlx", text.encode(), item)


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
    ctx.out.mkdir(parents=True, exist_ok=True)
    clean_partial(ctx.out)
    # Two items at a time: one item's hashing and writing (which release the GIL) overlap the
    # next one's edit; the edit kernels serialise their own parallel passes.
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="usdbrdf-extract") as pool:
        for _ in pool.map(lambda item: extract_item(item, ctx.out), ctx.items):
            pass
    ctx.seconds["extract"] = time.perf_counter() - t0


# -- previews (hook for brdf_usd.render) ----------------------------------------------------


def previews(ctx: Context) -> bool:
    """Write a preview per material with ``brdf_usd.render.previews.write_material_preview``
    (a content-addressed image in ``ctx.out``); does nothing (and returns False) when no
    OpenGL context can be made.
    """
    from ..errors import RenderError
    from ..render.previews import write_material_preview

    try:
        for item in ctx.items:
            item.preview = Path(write_material_preview(item.table, ctx.out, item.name))
    except RenderError:
        return False
    return True


# -- integrate -----------------------------------------------------------------------------


def integrate(ctx: Context) -> None:
    """Author the published state and fallbacks in the edits layer; check dependencies."""
    from pxr import Sdf, UsdUtils

    t0 = time.perf_counter()
    stage = ctx.stage
    with A.editing(stage) as layer:
        for item in ctx.items:
            prim = stage.GetPrimAtPath(item.path)
            table_asset = A.anchored(layer, item.table)
            mtlx_asset = A.anchored(layer, item.mtlx)
            changed = False
            for name, kind, value in (
                (S.PUBLISHED_FILE, Sdf.ValueTypeNames.Asset, Sdf.AssetPath(table_asset)),
                (S.PUBLISHED_SHA, Sdf.ValueTypeNames.String, item.table_sha256),
                (S.PUBLISHED_MTLX, Sdf.ValueTypeNames.Asset, Sdf.AssetPath(mtlx_asset)),
            ):
                attr = prim.GetAttribute(name) or prim.CreateAttribute(name, kind)
                old = attr.Get()
                same = (old.path == value.path) if isinstance(value, Sdf.AssetPath) and old \
                    else old == value
                if not same:
                    attr.Set(value)
                    changed = True
            F.author_measured_shader(prim, table_asset, item.material.format, S.RENDER_CONTEXT)
            fb = item.fallback()
            F.author_preview_surface(prim, fb)
            F.author_openpbr(prim, F.openpbr_inputs(fb))
            if item.preview is not None:
                link_preview(prim, A.anchored(layer, item.preview))
            if changed or A.provenance(prim, "published").get("recipe") != item.recipe:
                A.set_provenance(prim, "published", {
                    "recipe": item.recipe, "source_sha256": item.sha256,
                    "table_sha256": item.table_sha256})
    _layers, _assets, unresolved = UsdUtils.ComputeAllDependencies(
        stage.GetRootLayer().realPath)
    ctx.unresolved = [str(u) for u in unresolved]
    ctx.seconds["integrate"] = time.perf_counter() - t0


# -- the whole run -------------------------------------------------------------------------


def report(ctx: Context) -> PublishReport:
    return PublishReport(
        stage=str(ctx.stage_path), out=str(ctx.out),
        materials=[i.to_dict() for i in ctx.items],
        written=[str(p) for i in ctx.items for p in i.written],
        unresolved=list(ctx.unresolved),
        seconds={k: round(v, 4) for k, v in ctx.seconds.items()},
    )


def publish(stage_path: str | os.PathLike, out: str | os.PathLike | None = None, *,
            wait: float = DEFAULT_WAIT, with_previews: bool = True) -> PublishReport:
    """Publish a stage (collect, validate, extract, previews, integrate) under its lock.

    Parameters
    ----------
    stage_path : the stage (its root layer gains the edits layer as a sublayer if missing).
    out : output folder for published tables and sidecars (default ``published/`` beside
        the stage).
    wait : seconds to wait for another publish of the same stage before
        :class:`~brdf_usd.errors.PublishLockedError`.
    with_previews : run the previews hook when the renderer provides it.
    """
    t0 = time.perf_counter()
    stage_path = Path(stage_path)
    open_stage(stage_path)  # a missing stage is a StageError before any lock file is made
    with stage_lock(stage_path, wait):
        ctx = collect(stage_path, out)
        validate(ctx)
        extract(ctx)
        if with_previews:
            t1 = time.perf_counter()
            previews(ctx)
            ctx.seconds["previews"] = time.perf_counter() - t1
        integrate(ctx)
    ctx.seconds["total"] = time.perf_counter() - t0
    return report(ctx)
