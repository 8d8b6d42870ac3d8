"""Publish, integrate: the version's layer and manifest, the version renamed into place
read-only, the stage pointed at it; the representations pipelines list."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

from ...errors import OutputError, StageError
from ...files import sha256_file
from .. import author as A
from .. import fallbacks as F
from .. import schema as S
from .. import versions as V
from ..previews import link_preview
from .collect import Context, Item, preview_settings

# -- integrate -----------------------------------------------------------------------------


def author_version_layer(path: Path, ctx: Context) -> None:
    """The version's layer: the published opinions of every material, on ``over`` prims (the
    layer holds nothing else, so it composes under the edits layer of the working stage), and
    beside it the measured shader's definition it names."""
    from pxr import Sdf, Usd

    layer = Sdf.Layer.CreateNew(str(path))
    if layer is None:
        raise OutputError(f"{path}: cannot create the version's layer")
    layer.documentation = (f"Published state of {ctx.stage_path.name} by brdf_usd "
                           f"({V.version_name(ctx.number)}); sublayered by the stage's edits "
                           "layer.")
    definition = path.parent / S.measured_definition().name
    shutil.copyfile(S.measured_definition(), definition)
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
        F.author_measured_shader(prim, table_asset, item.material.format, S.RENDER_CONTEXT,
                                 A.anchored(layer, definition))
        fb = item.fallback()
        F.author_preview_surface(prim, fb)
        F.author_openpbr(prim, F.openpbr_inputs(fb))
        if item.preview is not None:
            link_preview(prim, A.anchored(layer, item.preview))
        A.set_provenance(prim, "published", {
            "recipe": item.recipe, "source_sha256": item.sha256,
            "table_sha256": item.table_sha256})
    V.over_ancestors(layer)
    A.stamp_layer(layer, ctx.stage)
    if not layer.Save():
        raise OutputError(f"{path}: cannot save the version's layer")


def _manifest(ctx: Context, files: dict) -> dict:
    from ... import __version__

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
    t0 = time.perf_counter()
    _dependencies(ctx)  # every layer the stage reads, read before anything is renamed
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
        verified = V.load_verified(ctx.out)  # its hashes are known: the next publish trusts
        V.remember(verified, ctx.version, files)  # them while each file's stat is unchanged
        V.save_verified(ctx.out, verified)
        for item in ctx.items:  # paths of the finished version
            for attr in ("table", "mtlx", "rgl", "preview"):
                p = getattr(item, attr)
                if p is not None and p.parent.name.endswith(".staging"):
                    setattr(item, attr, ctx.version.folder / p.name)
            item.written = [ctx.version.folder / p.name for p in item.written]
        ctx.written += [ctx.version.folder / n for n in (V.LAYER_NAME, V.MANIFEST_NAME,
                                                         S.measured_definition().name)]
        ctx.written += [p for i in ctx.items for p in i.written]
    layer = A.find_edits_layer(ctx.stage)
    before = list(layer.subLayerPaths) if layer is not None else None
    try:
        if ctx.version is not None:
            ctx.pointed = V.point_to(ctx.stage, ctx.version)
        ctx.unresolved = _dependencies(ctx)
    except BaseException:
        # the stage keeps pointing where it did, and a version made by this publish goes
        if ctx.pointed and layer is not None:
            layer.subLayerPaths = before
            layer.Save()
            ctx.pointed = False
        if ctx.new_version and ctx.version is not None:
            V.discard_version(ctx.version)
            ctx.version, ctx.new_version = None, False
        raise
    ctx.seconds["integrate"] = time.perf_counter() - t0


def _dependencies(ctx: Context) -> list[str]:
    """The unresolved dependencies of the stage; a layer USD cannot read is a
    :class:`~brdf_usd.errors.StageError` naming it (one line)."""
    from pxr import Tf, UsdUtils

    root = ctx.stage.GetRootLayer().realPath
    try:
        _layers, _assets, unresolved = UsdUtils.ComputeAllDependencies(root)
    except Tf.ErrorException as exc:
        reason = str(exc).strip().splitlines()[-1].split(" : ", 1)[-1].strip(" '")
        raise StageError(f"{root}: a layer of the stage cannot be read ({reason}); nothing "
                         "was published") from None
    return [str(u) for u in unresolved]


def representations(ctx: Context, item: Item, staging_dir: str | None = None) -> list[dict]:
    """The item's files as pipelines list them (OpenPype/AYON style): ``name``, ``ext``,
    ``files``, ``stagingDir``, plus ``path``, ``sha256`` and, once integrated,
    ``publishedPath``.

    Before integration (extractors) the files are in the publish's own staging folder, which
    is ``stagingDir``; the integrator moves that folder into the version, and its
    representations keep the ``stagingDir`` the files were extracted to (``staging_dir``)
    with ``path`` = ``publishedPath`` in the version. A publish that changed nothing lists the
    current version's files, staged nowhere else.
    """
    files = (ctx.manifest or {}).get("files", {})
    exr = item.preview.with_suffix(".exr") if item.preview is not None else None
    out = []
    for name, path in (("table", item.table), ("mtlx", item.mtlx), ("rgl", item.rgl),
                       ("preview", item.preview), ("previewExr", exr)):
        if path is None:
            continue
        published = ctx.version is not None and path.parent == ctx.version.folder
        entry = files.get(path.name) if published else None
        sha = (entry["sha256"] if entry else item.table_sha256 if name == "table"
               else item.hashes.get(path.name) or sha256_file(path))
        rep = {"name": name, "ext": path.suffix.lstrip("."), "files": path.name,
               "stagingDir": staging_dir or str(path.parent), "path": str(path), "sha256": sha}
        if published:
            rep["publishedPath"] = str(path)
        out.append(rep)
    return out
