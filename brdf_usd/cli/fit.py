"""``usdbrdf fit``: fit an analytic model to a measured file or to every material of a stage."""

from __future__ import annotations

from pathlib import Path

import click

from .common import echo_json, format_params, is_stage

METRIC_CHOICE = click.Choice(["log", "l2"])


@click.command(
    "fit",
    epilog="""\b
Examples:
  usdbrdf fit gold.binary --model ggx --metric log --json
  usdbrdf fit gold.binary --model abc -o gold.abc.fit.json
  usdbrdf fit asset.usda --model ggx --model abc      # every measured material, cached by hash
""",
)
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--model", "models", multiple=True, default=("ggx",), show_default=True,
    help="Analytic model: ggx, ashikhmin_shirley or abc (repeat for several on a stage).",
)
@click.option("--metric", type=METRIC_CHOICE, default="log", show_default=True,
              help="Error metric the fit minimises (log: Löw et al. 2012; l2: cosine-weighted).")
@click.option("--cutoff", "cutoff_deg", type=float, default=80.0, show_default=True,
              help="Grazing cut-off in degrees: samples beyond it are ignored.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Also write the fit as JSON to this file (for `usdbrdf edit --fit`).")
@click.option("--material", help="Stage only: fit just this Material prim.")
@click.option("--force", is_flag=True, help="Stage only: refit even when the cached fit is valid.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(path, models, metric, cutoff_deg, output, material, force, as_json):
    """Fit an analytic model to PATH (a MERL .binary, an RGL .bsdf, or a USD stage).

    Prints the fitted parameters and the error under every metric. On a stage, writes
    BrdfFitAPI attributes on each measured Material (reused while the file hash matches).
    """
    from ..files import refuse_overwrite

    refuse_overwrite(output, [path])  # before anything is read
    if is_stage(path):
        from .stage import fit_stage_command

        raise SystemExit(fit_stage_command(str(path), list(models), metric, force, material,
                                           as_json))
    from dataclasses import replace

    from ..files import sha256_file
    from ..fit import fit
    from ..measured import load

    measured = load(path)
    sha = sha256_file(path)  # recorded, so `usdbrdf edit --fit` refuses it on another file
    results = []
    for model in models:
        f = fit(measured, model=model, metric=metric, cutoff_deg=cutoff_deg)
        results.append(replace(f, measured_sha256=sha))
    if output is not None:
        import json

        from ..files import atomic_write

        data = results[0].to_dict() if len(results) == 1 else [r.to_dict() for r in results]
        with atomic_write(output) as fh:
            fh.write((json.dumps(data, indent=2) + "\n").encode())
    if as_json:
        dicts = [r.to_dict() for r in results]
        echo_json(dicts[0] if len(dicts) == 1 else dicts)
        return
    for f in results:
        click.echo(f"{path}: {f.model} fit ({f.metric} metric) in {f.seconds:.3f} s, "
                   f"{f.samples} samples")
        click.echo(format_params(f.params))
        click.echo("  errors: " + ", ".join(f"{k} {v:.5g}" for k, v in f.errors.items()))
    if output is not None:
        click.echo(f"fit written to {output}")
