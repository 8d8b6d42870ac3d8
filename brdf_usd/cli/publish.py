"""``usdbrdf publish``: publish a stage as a new immutable version (collect -> validate ->
extract -> previews -> integrate), list its versions, prune old ones."""

from __future__ import annotations

from pathlib import Path

import click

from .common import echo_json


@click.command(
    "publish",
    epilog="""\b
Examples:
  usdbrdf publish shot.usda                      # a new version in published/vNNN/
  usdbrdf publish shot.usda --out /show/pub --json
  usdbrdf publish shot.usda --pyblish            # the same stages run as Pyblish plugins
  usdbrdf publish shot.usda --list               # versions, dates, manifests checked
  usdbrdf publish shot.usda --prune 3            # keep the last 3 (and the current one)
""",
)
@click.argument("stage", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder of the versions (default: published/ beside the stage).")
@click.option("--pyblish", "use_pyblish", is_flag=True,
              help="Run the publish through pyblish.util.publish and the plugins of pipeline/.")
@click.option("--wait", type=float, default=120.0, show_default=True,
              help="Seconds to wait for another publish of the same stage.")
@click.option("--no-previews", is_flag=True, help="Skip the preview images.")
@click.option("--emit", "emit", multiple=True, metavar="FORM",
              help="Also write each edited table in another form: 'rgl' (an RGL tensor file "
                   "that Mitsuba 3 renders, authored as brdf:published:rgl).")
@click.option("--list", "list_", is_flag=True,
              help="List the published versions (nothing is published).")
@click.option("--prune", type=int, default=None, metavar="N",
              help="Remove the versions before the last N, never the one the stage points at "
                   "(nothing is published).")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(stage, out, use_pyblish, wait, no_previews, emit, list_, prune, as_json):
    """Publish STAGE as a new version: validate every measured material, regenerate each
    edited table in its source format (content-addressed <material>.<hash>.<ext>, the source
    untouched), write MaterialX sidecars and previews, the version's layer with the published
    files, the measured shader and the UsdPreviewSurface / OpenPBR fallbacks, and a manifest
    with the sha256 of every file; then point the stage's edits layer at the version. A
    validation failure stops before anything is written; publishing again with nothing changed
    makes no new version. Finished versions are never modified.
    """
    from .. import pipeline
    from ..usd import publish as P

    if list_ and prune is not None:
        raise click.UsageError("--list and --prune: give one of them")
    if list_:
        rows = P.list_published(stage, out)
        if as_json:
            echo_json({"stage": str(stage), "versions": rows})
        else:
            print_versions(rows)
        return
    if prune is not None:
        removed = P.prune(stage, prune, out, wait=wait)
        if as_json:
            echo_json({"stage": str(stage), "removed": removed})
        else:
            click.echo(f"removed {len(removed)} version(s)"
                       + "".join(f"\n  {r}" for r in removed))
        return
    from ..errors import ValidationError

    try:
        if use_pyblish:
            context = pipeline.publish_pyblish(stage, out, wait=wait, previews=not no_previews,
                                               emit=emit)
            report = context.data["usdbrdfReport"]
        else:
            report = pipeline.publish(stage, out, wait=wait, previews=not no_previews,
                                      emit=emit)
    except ValidationError as exc:
        if not exc.problems:
            raise
        raise SystemExit(print_failure(stage, exc.problems, as_json)) from None
    if as_json:
        echo_json(report.to_dict())
        return
    print_report(report)


def print_failure(stage: Path, problems: list[str], as_json: bool) -> int:
    """A failed publish: one line per failed material on stderr (and, with ``--json``, the
    same as JSON on stdout); returns the exit code, 2."""
    from .common import one_line

    for line in problems:
        click.echo(f"usdbrdf: error: {one_line(line)}", err=True)
    if as_json:
        echo_json({"stage": str(stage), "ok": False, "errors": problems})
    return 2


def print_versions(rows: list[dict]) -> None:
    """One line per version: name, date, materials, files, manifest state, the current one."""
    for r in rows:
        state = "ok" if r["ok"] else "DAMAGED: " + "; ".join(r["problems"][:3]) + (
            f" (+{len(r['problems']) - 3} more)" if len(r["problems"]) > 3 else "")
        current = "  <- current" if r["current"] else ""
        click.echo(f"{r['version']}  {r['created'] or '?':25}  {r['materials'] or '?':>3} "
                   f"material(s)  {r['files'] or '?':>3} file(s)  manifest {state}{current}")


def print_report(report) -> None:
    """Human-readable summary of a publish report."""
    where = report.version_dir or report.out
    if report.new_version:
        click.echo(f"published {report.stage} -> {where} (new version {report.version})")
    else:
        click.echo(f"published {report.stage}: nothing changed, {report.version or 'no version'}"
                   f" {'is now' if report.pointed else 'is still'} current ({where})")
    for m in report.materials:
        state = "edited" if m["edited"] else "unedited"
        if m["reused"]:
            state += ", unchanged"
        click.echo(f"  {m['material']} ({m['model']}, {state})")
        click.echo(f"    table {m['file']}")
        click.echo(f"    mtlx  {m['mtlx']}")
        if m.get("rgl"):
            click.echo(f"    rgl   {m['rgl']}")
        if m.get("preview"):
            click.echo(f"    preview {m['preview']}")
    if report.new_version:
        linked = (f"{report.reused_files} file(s) hard-linked unchanged from an earlier "
                  "version or the preview cache")
        what = (f"previews included ({report.previews_rendered} preview(s) rendered, {linked})"
                if any(m.get("preview") for m in report.materials)
                else f"without previews ({linked})")
        click.echo(f"  {len(report.written)} file(s) written in {report.version}, {what}; "
                   f"the stage points at {report.version}")
    else:
        click.echo("  0 files written (nothing changed)")
    if report.unresolved:
        click.echo("  UNRESOLVED: " + ", ".join(report.unresolved))
