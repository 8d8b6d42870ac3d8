"""``usdbrdf demo``: the main job end to end on a small built-in (or given) asset."""

from __future__ import annotations

import re
import time
from pathlib import Path

import click

from ..errors import BrdfUsdError, StageError
from .common import echo_json

#: Synthetic materials the demo builds by default (brdf_usd.measured.synthetic presets).
DEMO_MATERIALS = ("gold", "red_plastic", "blue_satin")
#: The headline edit: rotate the hue of the specular lobe (first value within bounds is used).
HUES = (120.0, 60.0, 30.0)
MAX_DATA = 3


def _prim_name(stem: str) -> str:
    name = re.sub(r"[^A-Za-z0-9_]", "_", stem)
    return name if name[:1].isalpha() or name[:1] == "_" else f"m_{name}"


def demo_tables(folder: Path, data: Path | None) -> dict[str, Path]:
    """Measured files for the demo: synthetic presets written once, or up to 3 from ``data``."""
    if data is not None:
        files = sorted(p for p in Path(data).iterdir()
                       if p.suffix in (".binary", ".merl", ".bsdf") and p.is_file())
        if not files:
            raise StageError(f"--data {data}: no measured files (.binary, .bsdf) in it")
        return {_prim_name(p.stem): p for p in files[:MAX_DATA]}
    from ..measured.synthetic import synthetic_merl

    src = folder / "source"
    src.mkdir(parents=True, exist_ok=True)
    out = {}
    for seed, name in enumerate(DEMO_MATERIALS):
        path = src / f"{name}.binary"
        if not path.is_file():
            table, _ = synthetic_merl(seed=seed, preset=name)
            table.save(path)
        out[name] = path
    return out


def run_demo(folder: Path, data: Path | None = None, *, previews: bool = True) -> dict:
    """Build, fit, edit and publish the demo asset in ``folder``; return what was made."""
    from ..usd import ops
    from ..usd.build import build_demo_asset
    from ..usd.publish import publish

    t0 = time.perf_counter()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    steps = {}
    stage = folder / "shot.usda"
    if not stage.is_file():
        tables = demo_tables(folder, data)
        build_demo_asset(folder, tables)
    steps["build"] = time.perf_counter() - t0
    t = time.perf_counter()
    fits = ops.fit_stage(stage, ["ggx"], "log")
    steps["fit"] = time.perf_counter() - t
    t = time.perf_counter()
    first = fits[0].material
    edit = None
    for hue in HUES:
        try:
            edit = ops.edit_stage(stage, first, "ggx", hue={"specular": float(f"{hue:+g}")})
            break
        except BrdfUsdError:
            continue
    if edit is None:
        raise StageError(f"{stage}: no hue edit of {first} stays within the specular bounds")
    if len(fits) > 1:
        rough = fits[1].fit.params["roughness"]
        ops.edit_stage(stage, fits[1].material, "ggx",
                       sets={"roughness": float(f"{min(1.0, 1.5 * rough):.4g}")})
    steps["edit"] = time.perf_counter() - t
    t = time.perf_counter()
    report = publish(stage, with_previews=previews)
    steps["publish"] = time.perf_counter() - t
    return {
        "folder": str(folder), "stage": str(stage),
        "edits_layer": str(stage.with_name("shot.edits.usda")),
        "fits": [f.to_dict() for f in fits], "edit": edit.to_dict(),
        "publish": report.to_dict(),
        "seconds": {k: round(v, 3) for k, v in steps.items()},
    }


@click.command(
    "demo",
    epilog="""\b
Examples:
  usdbrdf demo /tmp/demo                       # 3 synthetic measured materials
  usdbrdf demo /tmp/demo --data ~/merl         # up to 3 real MERL/RGL files from a folder
""",
)
@click.argument("folder", required=False, default="usdbrdf-demo",
                type=click.Path(file_okay=False, path_type=Path))
@click.option("--data", type=click.Path(exists=True, file_okay=False, path_type=Path),
              default=None, help="Folder of measured files to use instead of synthetic ones.")
@click.option("--no-previews", is_flag=True, help="Skip the preview images.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(folder, data, no_previews, as_json):
    """Build a small asset (a shot referencing measured materials and payloaded geometry),
    fit GGX to each material, edit the hue of the first one's specular lobe, make the second
    rougher, publish, and print what was made and where. Running it again reuses the cached
    fits and publishes nothing new."""
    result = run_demo(folder, data, previews=not no_previews)
    if as_json:
        echo_json(result)
        return
    from ..usd.publish import PublishReport
    from .publish import print_report

    click.echo(f"demo asset in {result['folder']}")
    click.echo(f"  stage        {result['stage']}")
    click.echo(f"  edits layer  {result['edits_layer']}")
    for f in result["fits"]:
        state = "cached" if f["reused"] else "fitted"
        click.echo(f"  fit ggx {state}: {f['material']} (log error {f['error']:.4g})")
    e = result["edit"]
    click.echo(f"  edit {e['material']}: " + ", ".join(
        f"{k} delta {v}" for k, v in e["deltas"].items()))
    p = result["publish"]
    print_report(PublishReport.from_dict(p))
    click.echo("next: usdbrdf inspect " + result["stage"])
