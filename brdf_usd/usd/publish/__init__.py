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

Layout: :mod:`.collect`, :mod:`.validate`, :mod:`.extract` (plan, extract, previews),
:mod:`.integrate`, and :mod:`.history` (list and prune the versions of a stage); this front
runs them (:func:`publish`) and re-exports their names.
"""


from __future__ import annotations

import os
import time
from pathlib import Path

from ..lock import DEFAULT_WAIT, stage_lock
from ..stage import check_stage_file
from .collect import (
    EMIT_FORMATS,
    Context,
    Item,
    PublishReport,
    check_emit,
    collect,
    collect_item,
    default_out,
    fingerprint,
    preview_settings,
)
from .extract import (
    HASH_CHARS,
    clean_partial,
    discard,
    extract,
    extract_item,
    plan,
    preview_item,
    preview_key,
    previews,
)
from .history import current_version, list_published, prune
from .integrate import author_version_layer, integrate, representations
from .validate import STASH_BYTES, check_context, check_output, release, validate, validate_item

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
    check_stage_file(stage_path)  # a missing stage is a StageError before any lock file is made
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


__all__ = [
    "EMIT_FORMATS", "HASH_CHARS", "STASH_BYTES", "Context", "Item", "PublishReport",
    "author_version_layer", "check_context", "check_emit", "check_output", "clean_partial",
    "collect", "collect_item", "current_version", "default_out", "discard", "extract",
    "extract_item", "fingerprint", "integrate", "list_published", "plan", "preview_item",
    "preview_key", "preview_settings", "previews", "prune", "publish", "release", "report",
    "representations", "validate", "validate_item",
]
