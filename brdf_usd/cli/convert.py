"""``usdbrdf convert``: convert between measured formats (RGL <-> MERL, MERL/RGL re-saves)."""

from __future__ import annotations

from pathlib import Path

import click

from .common import echo_json


@click.command(
    "convert",
    epilog="""\b
Examples:
  usdbrdf convert chm_orange_rgb.bsdf chm_orange.binary     # RGL -> MERL (resampled)
  usdbrdf convert gold.binary gold.bsdf                     # MERL -> RGL (resampled)
  usdbrdf convert gold_edited.binary gold_copy.binary --json
""",
)
@click.argument("input_path", metavar="IN", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("output_path", metavar="OUT", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(input_path, output_path, as_json):
    """Convert the measured file IN to OUT; OUT's extension picks the format.

    .binary/.merl writes a MERL table (an RGL file is resampled at the MERL bin centres;
    directions below the horizon or outside the measured domain become unmeasured); .bsdf
    writes an RGL tensor file (a MERL table is resampled with a parameterisation built
    for its lobe, as Mitsuba 3's measured BSDF reads it; an RGL file is re-saved). OUT is
    written atomically; IN is never modified.
    """
    from ..measured.convert import convert

    info = convert(input_path, output_path)
    if as_json:
        echo_json(info)
        return
    how = "resampled" if info["resampled"] else "re-saved"
    click.echo(
        f"{info['output']}: {info['output_format']} ({how} from {info['input_format']} "
        f"{info['input']}), {info['coefficients']} coefficients, "
        f"{info['measured_fraction']:.1%} measured, {info['bytes']} bytes, "
        f"{info['seconds']:.2f} s"
    )
