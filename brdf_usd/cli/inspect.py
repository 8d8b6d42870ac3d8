"""``usdbrdf inspect``: describe a measured file or the measured materials of a stage."""

from __future__ import annotations

from pathlib import Path

import click

from .common import echo_json, is_stage


def describe(path: Path) -> dict:
    """Format, size, hash and value statistics of a measured file."""
    import numpy as np

    from ..files import sha256_file
    from ..measured import load

    m = load(path)
    rho = m.samples
    measured = m.valid.all(axis=1)
    with np.errstate(all="ignore"):
        stats = {
            "min": np.nanmin(rho, axis=0).tolist(),
            "median": np.nanmedian(rho, axis=0).tolist(),
            "max": np.nanmax(rho, axis=0).tolist(),
        }
    return {
        "path": str(path),
        "format": m.format,
        "bytes": path.stat().st_size,
        "sha256": sha256_file(path),
        "coefficients": len(m),
        "measured": int(measured.sum()),
        "measured_fraction": float(measured.mean()),
        "negative_coefficients": int((m.coefficients[m.valid] < 0).sum()),
        "rho": stats,
    }


@click.command(
    "inspect",
    epilog="""\b
Examples:
  usdbrdf inspect gold.binary
  usdbrdf inspect asset.usda --json     # materials, fits, edits, published state
""",
)
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(path, as_json):
    """Describe PATH: a measured file (format, size, hash, value ranges) or a USD stage."""
    if is_stage(path):
        raise SystemExit(inspect_stage(path, as_json))
    info = describe(path)
    if as_json:
        echo_json(info)
        return
    click.echo(f"{info['path']}: {info['format']} measured BRDF, {info['bytes']} bytes")
    click.echo(f"  sha256       {info['sha256']}")
    click.echo(f"  coefficients {info['coefficients']} ({info['measured_fraction']:.1%} measured,"
               f" {info['negative_coefficients']} negative)")
    for key in ("min", "median", "max"):
        vals = ", ".join(f"{v:.4g}" for v in info["rho"][key])
        click.echo(f"  rho {key:<8} {vals} 1/sr")


def inspect_stage(path: Path, as_json: bool) -> int:
    """The stage's materials (:func:`.stage.inspect_stage_command`) and the published version
    it points at."""
    from ..usd import ops
    from ..usd.publish import current_version

    if as_json:
        echo_json({**ops.describe_stage(str(path)), "published_version": current_version(path)})
        return 0
    from .stage import inspect_stage_command

    code = inspect_stage_command(str(path), False)
    v = current_version(path)
    if v is None:
        click.echo("published version: none (run `usdbrdf publish`)")
    else:
        state = "" if v["exists"] else " (MISSING)"
        click.echo(f"published version: {v['version']} of {v['versions']} in "
                   f"{Path(v['folder']).parent}{state}; list them with `usdbrdf publish "
                   f"{path} --list`")
    return code
