"""``usdbrdf interpolate``: interpolate two measured materials through their fits."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..errors import HashMismatchError, OutputError, ParameterValueError
from .common import echo_json, format_params, parse_assignments


def read_fit(fit_file: Path, measured_path: Path, model: str | None):
    """A fit written by ``usdbrdf fit -o``, checked against the model and the file's hash."""
    from ..files import sha256_file
    from ..fit import Fit

    try:
        f = Fit.from_dict(json.loads(fit_file.read_text()))
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ParameterValueError(f"{fit_file}: not a fit written by `usdbrdf fit -o` ({exc})") \
            from None
    if model and model != f.model:
        raise ParameterValueError(f"{fit_file}: is a {f.model!r} fit, but --model is {model!r}")
    if f.measured_sha256 and f.measured_sha256 != sha256_file(measured_path):
        raise HashMismatchError(f"{fit_file}: was made on another file than {measured_path} "
                                "(sha256 differs); refit")
    return f


def parse_t(t: float, t_params: tuple[str, ...]) -> float | dict[str, float]:
    """``--t`` and ``--t-param NAME=T`` as the ``t`` of
    :func:`brdf_usd.edit.interpolate.interpolate`."""
    per = parse_assignments(t_params, "--t-param")
    if not per:
        return t
    out: dict[str, float] = {"*": t}
    for name, text in per.items():
        try:
            out[name] = float(text)
        except ValueError:
            raise ParameterValueError(f"--t-param {name}={text}: expected a number in [0, 1]") \
                from None
    return out


@click.command(
    "interpolate",
    epilog="""\b
Examples:
  usdbrdf interpolate gold.binary red_plastic.binary --t 0.5 -o mix.binary
  usdbrdf interpolate a.binary b.binary --t 0 --t-param roughness=0.8 -o a_rough.binary --json
  usdbrdf interpolate a.binary b.binary --fit-a a.fit.json --fit-b b.fit.json -o mix.binary
  usdbrdf interpolate shot.usda --material /World/Looks/gold --material /World/Looks/red \\
      -t 0.3 --name gold_red      # a new Material on the stage; publish writes its table
""",
)
@click.argument("path_a", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("path_b", type=click.Path(dir_okay=False, path_type=Path), required=False)
@click.option("-t", "--t", "t", type=float, default=0.5, show_default=True,
              help="Interpolation parameter in [0, 1] for every parameter (0: A, 1: B).")
@click.option("--t-param", "t_params", multiple=True, metavar="NAME=T",
              help="Per-parameter t overriding --t: roughness=0.2 (repeatable).")
@click.option("--model", help="Model to fit and interpolate (default ggx, or the fits' model).")
@click.option("--metric", type=click.Choice(["log", "l2"]), default="log", show_default=True,
              help="Metric of the fits made when no --fit-a/--fit-b is given.")
@click.option("--fit-a", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Fit of A written by `usdbrdf fit -o` (skips fitting A).")
@click.option("--fit-b", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Fit of B written by `usdbrdf fit -o` (skips fitting B).")
@click.option("--blend", metavar="auto|B",
              help="Large-edit blend of each edit: 0 differential (default), 1 parametric, auto.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Interpolated measured file to write (same format as A and B).")
@click.option("--material", "materials", multiple=True, metavar="PRIM",
              help="Stage only: the two Materials to interpolate (give it twice: A, then B).")
@click.option("--name", help="Stage only: name of the new Material (a sibling of A).")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(path_a, path_b, t, t_params, model, metric, fit_a, fit_b, blend, output, materials,
            name, as_json):
    """Interpolate the measured materials PATH_A and PATH_B, or two Materials of a stage.

    With fits p1, p2: p_I = p1 + t (p2 - p1) in each parameter's space (log for roughness,
    Oklab for colours); A and B are each edited to p_I and the two results averaged with
    weights by parameter-space distance, so t=0 gives A and t=1 gives B exactly. Of another
    format or sampling (RGL with MERL, two RGL files sampled differently), both are resampled
    on the MERL grid first and the result is a MERL table. On a stage (PATH_A a stage,
    --material twice, --name) the result is a new Material referencing both sources, stored in
    the edits layer; `usdbrdf publish` writes its table like any other.
    """
    from ..edit.interpolate import interpolate, interpolation_weights
    from ..fit import fit
    from ..measured import load
    from .common import is_stage, parse_blend

    if is_stage(path_a):
        _stage(path_a, path_b, materials, name, parse_t(t, t_params), model, blend, as_json)
        return
    if materials or name:
        raise ParameterValueError("--material and --name are for a stage; give two measured "
                                  "files and -o otherwise")
    if path_b is None:
        raise ParameterValueError("give two measured files PATH_A PATH_B (or a stage with "
                                  "--material twice and --name)")
    if output is None:
        raise OutputError("give -o/--output for the interpolated file (sources are never "
                          "modified)")
    from ..files import refuse_overwrite

    refuse_overwrite(output, [path_a, path_b, fit_a, fit_b])
    t_value = parse_t(t, t_params)
    blend_v = parse_blend(blend)
    a, b = load(path_a), load(path_b)
    fa = read_fit(fit_a, path_a, model) if fit_a else None
    fb = read_fit(fit_b, path_b, model) if fit_b else None
    model = model or (fa.model if fa else fb.model if fb else "ggx")
    if fa and fb and fa.model != fb.model:
        raise ParameterValueError(f"{fit_a} is a {fa.model!r} fit and {fit_b} a {fb.model!r} "
                                  "fit; interpolation needs one model")
    from ..edit.interpolate import same_sampling
    from ..models import MODELS
    from ..models.space import check_t

    m = MODELS[model]
    check_t(m, t_value)  # bad t before any fitting
    resampled = not same_sampling(a, b)
    fa = fa or fit(a, model=model, metric=metric)
    fb = fb or fit(b, model=model, metric=metric)
    result = interpolate(a, fa, b, fb, t_value, blend=blend_v)
    p_i, w1, w2 = interpolation_weights(m, fa.params, fb.params, t_value)
    result.save(output)
    report = {
        "a": str(path_a), "b": str(path_b), "output": str(output), "model": m.name,
        "t": t_value, "fit_a": fa.params, "fit_b": fb.params, "interpolated": p_i,
        "weights": [w1, w2], "blend": blend_v, "resampled_to_merl": resampled,
    }
    if as_json:
        echo_json(report)
        return
    click.echo(f"{path_a} -> {path_b}: {m.name} interpolated, weights {w1:.3g} / {w2:.3g}"
               + (" (both resampled on the MERL grid)" if resampled else ""))
    click.echo(format_params(p_i))
    click.echo(f"wrote {output}")


def _stage(stage, extra, materials, name, t, model, blend, as_json) -> None:
    """``usdbrdf interpolate STAGE --material A --material B --name NEW``."""
    from ..usd.interpolate import interpolate_stage
    from .common import parse_blend

    if extra is not None:
        raise ParameterValueError(f"{extra}: on a stage, give the materials with --material")
    if len(materials) != 2 or not name:
        raise ParameterValueError("on a stage give --material A --material B and --name NEW")
    r = interpolate_stage(stage, materials[0], materials[1], t, name, model or "ggx",
                          parse_blend(blend))
    if as_json:
        echo_json(r.to_dict())
        return
    click.echo(f"{r.material}: {r.model} interpolation of {r.sources[0]} and {r.sources[1]}, "
               f"weights {r.weights[0]:.3g} / {r.weights[1]:.3g}"
               + (" (resampled on the MERL grid)" if r.resampled else ""))
    click.echo(format_params(r.params))
    click.echo(f"run `usdbrdf publish {stage}` to write its table")
