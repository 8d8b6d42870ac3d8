"""Publish hooks for pipelines: a plain function, and the Pyblish plugins of ``pipeline/``.

>>> from brdf_usd.pipeline import publish
>>> report = publish("shot.usda", out="published")          # doctest: +SKIP
>>> report.written                                          # doctest: +SKIP

The Pyblish plugins (collect -> validate -> extract -> integrate, family ``usdbrdf.material``,
one plugin per file, hosts ``python``, ``shell`` and ``usdbrdf``) live in the folder
:func:`plugin_dir` returns; put it on ``PYBLISHPLUGINPATH`` or call :func:`register_pyblish`,
then run ``pyblish.util.publish`` with ``context.data["usdbrdfStage"]`` (or
``context.data["currentFile"]``, or ``$USDBRDF_STAGE``) set. :func:`publish_pyblish` does
exactly that. Each instance carries plain data (``primPath``, ``stagePath``, ...) and, once
integrated, its ``representations`` (name, ext, files, stagingDir, path, sha256).
"""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path

from .usd.lock import DEFAULT_WAIT
from .usd.publish import PublishReport

#: The Pyblish host :func:`publish_pyblish` registers (the plugins also run in ``python``, the
#: host Pyblish always registers, and ``shell``, its command line's).
HOST = "usdbrdf"


def plugin_dir() -> Path:
    """The folder of the Pyblish plugins (in the wheel, or the checkout's ``pipeline/``)."""
    from .usd.schema import pipeline_dir

    return pipeline_dir()


def publish(stage_path: str | os.PathLike, out: str | os.PathLike | None = None, *,
            wait: float = DEFAULT_WAIT, previews: bool = True,
            emit: tuple[str, ...] = ()) -> PublishReport:
    """Publish a stage without Pyblish: collect, validate, extract, integrate, under a lock.

    Raises :class:`~brdf_usd.errors.ValidationError` (nothing written) when a material fails
    validation, :class:`~brdf_usd.errors.PublishLockedError` when another publish of the stage
    holds the lock for longer than ``wait`` seconds. ``emit``: extra forms of each edited
    table (``("rgl",)``: an RGL tensor file, see :func:`brdf_usd.usd.publish.publish`).
    """
    from .usd.publish import publish as run

    return run(stage_path, out, wait=wait, with_previews=previews, emit=emit)


def register_pyblish() -> Path:
    """Register the plugin folder with Pyblish (idempotent); return it."""
    import pyblish.api

    folder = plugin_dir()
    if str(folder) not in [os.path.normpath(p) for p in pyblish.api.registered_paths()]:
        pyblish.api.register_plugin_path(str(folder))
    return folder


def publish_pyblish(stage_path: str | os.PathLike, out: str | os.PathLike | None = None, *,
                    wait: float = DEFAULT_WAIT, previews: bool = True,
                    emit: tuple[str, ...] = ()):
    """Run ``pyblish.util.publish`` with the plugins on a stage; return the Pyblish context.

    A failed plugin raises its error here (the first one, as a BrdfUsdError when it was one),
    so a caller sees the same errors as with :func:`publish`.
    """
    import pyblish.api
    import pyblish.util

    from .errors import BrdfUsdError, ValidationError
    from .usd.stage import open_stage

    open_stage(stage_path)
    register_pyblish()
    pyblish.api.register_host(HOST)
    context = pyblish.api.Context()
    context.data["currentFile"] = str(stage_path)
    if out is not None:
        context.data["usdbrdfOut"] = str(out)
    context.data["usdbrdfWait"] = wait
    context.data["usdbrdfPreviews"] = previews
    context.data["usdbrdfEmit"] = list(emit)
    try:
        with _quiet_pyblish():
            pyblish.util.publish(context)
    finally:  # a run cut short (by a plugin pyblish did not reach) leaves nothing behind
        from .usd.publish import discard

        lock = context.data.pop("usdbrdfLock", None)
        session = context.data.get("usdbrdfSession")
        if session is not None and session.staging is not None:
            discard(session)
        if lock is not None:
            lock.close()
    failed = [r for r in context.data.get("results", []) if r.get("error")]
    if failed:
        lines = _failure_lines(failed)
        first = failed[0]["error"]
        if len(lines) == 1 and isinstance(first, BrdfUsdError):
            first.problems = lines
            raise first
        raise ValidationError(f"{stage_path}: pyblish publish failed: " + "; ".join(lines),
                              problems=lines)
    return context


def _failure_lines(results: list[dict]) -> list[str]:
    """One line per failed material (a material's errors from several plugins joined), then
    one per failed plugin of the whole publish; each names its prim or the stage."""
    per_material: dict[str, list[str]] = {}
    others: list[str] = []
    for r in results:
        instance, message = r.get("instance"), str(r["error"])
        prim = instance.data.get("primPath") if instance is not None else None
        if prim is None:
            others.append(message)
            continue
        messages = per_material.setdefault(prim, [])
        text = message if message.startswith(prim) else f"{prim}: {message}"
        if text not in messages:
            messages.append(text)
    return ["; ".join(m) for m in per_material.values()] + list(dict.fromkeys(others))


@contextlib.contextmanager
def _quiet_pyblish():
    """Pyblish's own reports of a failure, for the duration of a run: it prints each error on
    stdout (which would break ``--json``), logs each traceback on ``pyblish.plugin`` and why it
    stopped on ``pyblish.logic``; the errors are reported once, by :func:`publish_pyblish`.
    Our plugins' own log records (``pyblish.<Plugin>``) still go through."""
    import io

    names = ("pyblish.plugin", "pyblish.util", "pyblish.logic")
    loggers = [logging.getLogger(n) for n in names]
    levels = [log.level for log in loggers]
    for log in loggers:
        log.setLevel(logging.CRITICAL + 1)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        for log, level in zip(loggers, levels, strict=True):
            log.setLevel(level)
