"""``usdbrdf validate``: plausibility of a measured file, or a stage's whole contract."""

from __future__ import annotations

from pathlib import Path

import click

from .common import echo_json, echo_verdict, is_stage


@click.command(
    "validate",
    epilog="""\b
Examples:
  usdbrdf validate gold_edited.binary         # exit 1 when albedo exceeds 1 beyond tolerance
  usdbrdf validate asset.usda --json          # schema, files and hashes, bounds, plausibility
""",
)
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(path, as_json):
    """Check that PATH is physically plausible: directional albedo <= 1, reciprocity.

    Exit code 0 when plausible, 1 when not (the report says why), 2 for bad input.
    """
    if is_stage(path):
        from .stage import validate_stage_command

        raise SystemExit(validate_stage_command(str(path), as_json))
    from ..measured import load
    from ..physics import verdict

    report = verdict(load(path))
    data = {"path": str(path), **report.to_dict()}
    if as_json:
        echo_json(data)
    else:
        echo_verdict(report, str(path))
    if not report.ok:
        raise SystemExit(1)
