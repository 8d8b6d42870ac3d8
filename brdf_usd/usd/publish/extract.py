"""Publish, plan -> extract -> previews: the staging folder of the next version (or none when
nothing changed), the edited tables, MaterialX sidecars and RGL forms, and cached previews."""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ..._progress import progress
from ...errors import OutputError, ValidationError
from ...files import atomic_write, sha256_bytes, sha256_file
from .. import author as A
from .. import fallbacks as F
from .. import versions as V
from .collect import Context, Item, preview_settings
from .validate import _stash, _unstash, release

#: Leftover temporary files of :func:`brdf_usd.files.atomic_write` for published names.
_TMP = re.compile(r"^\..+\.[0-9a-f]{16}\.[A-Za-z0-9]+\..+\.tmp$")
HASH_CHARS = 16


# -- plan (under the lock) -----------------------------------------------------------------


def _intact(version: V.Version, verified: dict) -> dict | None:
    """A version's manifest when its files are all there with their content (sha256, spared
    for files whose stat is the one they had when last verified), else None."""
    try:
        manifest = V.read_manifest(version)
    except OutputError:
        return None
    return manifest if not V.check_files(version, manifest, verified=verified) else None


def _previews_possible() -> bool:
    from ...render.context import egl_status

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
    verified = V.load_verified(ctx.out)
    before = dict(verified)
    for version in candidates:
        manifest = _intact(version, verified)
        if verified != before:
            V.save_verified(ctx.out, verified)
            before = dict(verified)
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
    from ...measured import load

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
            from ..ops import edited_table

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
        item.table, item.table_sha256 = _extract_source(item, ctx), item.sha256
    text = F.mtlx_document(item.name, F.openpbr_inputs(item.fallback()))
    ok, message = F.validate_mtlx(text)
    if not ok:  # a bug, not bad input: the document is built from checked parameters
        raise ValidationError(f"{item.path}: MaterialX fallback does not validate: {message}")
    item.mtlx, _ = _write_addressed(out, item.name, ".mtlx", text.encode(), item)


def _extract_source(item: Item, ctx: Context) -> Path:
    """An unedited material's measured file, copied into the version under its content
    address (``<material>.<hash>.<ext>``), so that the version folder holds everything it
    references. A hard link to the latest version's copy when its manifest lists that file
    with this sha256, size and modification time (read-only since; not read again), never to
    the source (the finished version is made read-only, which would change the source's mode).
    """
    import hashlib

    source = item.material.require_file()
    target = ctx.staging / f"{item.name}.{item.sha256[:HASH_CHARS]}{source.suffix}"
    if ctx.latest is not None:
        version, manifest = ctx.latest
        entry = manifest.get("files", {}).get(target.name)
        previous = version.folder / target.name
        if (isinstance(entry, dict) and entry.get("sha256") == item.sha256
                and previous.is_file()
                and V.file_entry(previous, item.sha256) == {**entry, "sha256": item.sha256}):
            V.link_or_copy(previous, target)
            item.linked += 1
    if not target.exists():
        digest = hashlib.sha256()
        with open(source, "rb") as src, atomic_write(target) as dst:
            while chunk := src.read(1 << 20):
                digest.update(chunk)
                dst.write(chunk)
        if digest.hexdigest() != item.sha256:
            target.unlink()
            raise OutputError(f"{source}: the measured file changed while publishing "
                              "(its sha256 no longer matches the collected one); publish again")
    item.written.append(target)
    item.hashes[target.name] = item.sha256
    return target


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
    from ...measured import load
    from ...measured.rgl.writer import resample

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
        jobs = pool.map(lambda item: extract_item(item, ctx), ctx.items)
        for _ in progress(jobs, total=len(ctx.items), desc="publishing tables"):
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
    from ...render.previews import write_material_preview

    item.preview_key = preview_key(item)
    folder = ctx.out / V.CACHE_DIR / "previews" / item.preview_key
    folder.parent.mkdir(parents=True, exist_ok=True)
    png = _cached(folder)
    if png is None:
        from ...measured import load

        measured = _unstash(item)
        if measured is None:
            measured = load(item.table)  # the one read of a table that is not in memory
        tmp = Path(tempfile.mkdtemp(prefix=f".{item.preview_key}.", dir=folder.parent))
        try:
            write_material_preview(measured, tmp, item.name, table_sha256=item.table_sha256)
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
    from ...errors import RenderError

    t0 = time.perf_counter()
    try:
        for item in progress(ctx.items, total=len(ctx.items), desc="previews"):
            preview_item(item, ctx)
        ctx.previews_made = True
    except RenderError:
        for item in ctx.items:
            item.preview = None
            _unstash(item)
        ctx.previews_made = False
    ctx.seconds["previews"] = time.perf_counter() - t0
    return ctx.previews_made
