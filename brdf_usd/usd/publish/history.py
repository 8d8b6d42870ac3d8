"""The published versions of a stage: list (manifests checked), prune, the current one."""

from __future__ import annotations

import os
from pathlib import Path

from ...errors import OutputError, ParameterValueError
from .. import author as A
from .. import versions as V
from ..lock import DEFAULT_WAIT, stage_lock
from ..stage import check_stage_file, open_stage
from .collect import default_out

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

    if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
        raise ParameterValueError(f"--prune {keep!r}: the number of versions to keep must be a "
                                  "whole number >= 1")
    stage_path = Path(stage_path)
    out = Path(out).resolve() if out is not None else default_out(stage_path)
    check_stage_file(stage_path)  # a missing stage is a StageError before any lock file is made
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
