"""``usdbrdf publish``: regenerate edited tables and fallbacks of a stage (collect -> validate ->
extract -> integrate)."""

from __future__ import annotations

from pathlib import Path

import click

from .common import echo_json


@click.command(
    "publish",
    epilog="""\b
Examples:
  usdbrdf publish shot.usda                      # tables into published/ beside the stage
  usdbrdf publish shot.usda --out /show/pub --json
  usdbrdf publish shot.usda --pyblish            # the same stages run as Pyblish plugins
""",
)
@click.argument("stage", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder for published tables and sidecars (default: published/ "
                   "beside the stage).")
@click.option("--pyblish", "use_pyblish", is_flag=True,
              help="Run the publish through pyblish.util.publish and the plugins of pipeline/.")
@click.option("--wait", type=float, default=120.0, show_default=True,
              help="Seconds to wait for another publish of the same stage.")
@click.option("--no-previews", is_flag=True, help="Skip the preview images.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(stage, out, use_pyblish, wait, no_previews, as_json):
    """Publish STAGE: validate every measured material, regenerate each edited table in its
    source format (content-addressed <material>.<hash>.<ext>, atomic, the source untouched),
    write MaterialX sidecars, and author the published files, the measured shader and the
    UsdPreviewSurface / OpenPBR fallbacks into the stage's edits layer. A validation failure
    stops before anything is written; publishing again with nothing changed writes nothing.
    """
    from .. import pipeline

    if use_pyblish:
        context = pipeline.publish_pyblish(stage, out, wait=wait, previews=not no_previews)
        report = context.data["usdbrdfReport"]
    else:
        report = pipeline.publish(stage, out, wait=wait, previews=not no_previews)
    if as_json:
        echo_json(report.to_dict())
        return
    print_report(report)


def print_report(report) -> None:
    """Human-readable summary of a publish report."""
    click.echo(f"published {report.stage} -> {report.out}")
    for m in report.materials:
        state = "edited" if m["edited"] else "unedited"
        if m["reused"]:
            state += ", unchanged"
        click.echo(f"  {m['material']} ({m['model']}, {state})")
        click.echo(f"    table {m['file']}")
        click.echo(f"    mtlx  {m['mtlx']}")
        if m.get("preview"):
            click.echo(f"    preview {m['preview']}")
    click.echo(f"  {len(report.written)} file(s) written"
               + ("" if report.written else " (nothing changed)"))
    if report.unresolved:
        click.echo("  UNRESOLVED: " + ", ".join(report.unresolved))
