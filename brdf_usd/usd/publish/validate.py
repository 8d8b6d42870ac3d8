"""Publish, validate: every problem of every item (bounds, files, hashes, the verdict of the
edited table itself) before anything is written; the judged tables kept for extract."""

from __future__ import annotations

import os
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ..._progress import progress
from ...errors import BrdfUsdError, ValidationError
from .. import author as A
from .. import versions as V
from .collect import Context, Item, default_out

#: Bytes of edited tables validate may keep in memory for extract (beyond: recomputed).
STASH_BYTES = 512 * 2**20

_stash_lock = threading.Lock()
_stashed = [0]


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
        from ...measured import load
        from ..ops import edit_verdict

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
    if ctx.out == default_out(ctx.stage_path) and A.link_outside(ctx.out, ctx.out.parent):
        problems.append(f"{ctx.out}: is a link to {ctx.out.resolve()}, outside the stage's "
                        "folder; refusing to publish through it (give --out to publish there)")
    problems += V.squatters(ctx.out)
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
        found = progress(pool.map(validate_item, ctx.items), total=len(ctx.items),
                         desc="validating")
        found = [item_problems for item_problems in found if item_problems]
    problems = [p for item_problems in found for p in item_problems]
    lines = ["; ".join(item_problems) for item_problems in found]  # one per failed material
    if not problems:
        problems = lines = check_context(ctx)
    ctx.seconds["validate"] = time.perf_counter() - t0
    if problems:
        release(ctx)
        raise ValidationError(
            f"{ctx.stage_path}: publish stopped before writing anything: " + "; ".join(problems),
            problems=lines)


def release(ctx: Context) -> None:
    """Drop the edited tables validate kept (a publish that stops early)."""
    for item in ctx.items:
        _unstash(item)
