"""``usdbrdf edit``: edit fitted parameters and carry the edit into the measured data."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from ..edit.transfer import DEFAULT_TRANSFER, check_transfer
from ..errors import HashMismatchError, OutputError, ParameterValueError
from .common import (
    echo_json,
    echo_verdict,
    format_params,
    is_stage,
    parse_assignments,
    parse_blend,
    parse_request,
)


def edited_parameters(model, fitted: dict, request: dict) -> dict:
    """The edited parameters of a file edit: the flags' numbers (:func:`.common.parse_request`)
    through :func:`brdf_usd.edit.edit_request` against the fit, as a stage edit resolves them
    (absolute ``--set`` values; colour offsets against the fit, replacing that component of a
    set colour's delta), then checked against the bounds."""
    from ..edit import apply_deltas, edit_request

    return model.check(apply_deltas(model, fitted, edit_request(model, fitted, **request)))


@click.command(
    "edit",
    epilog="""\b
Examples:
  usdbrdf edit gold.binary --model ggx --set roughness=0.3 --hue specular=+120 -o gold_blue.binary
  usdbrdf edit gold.binary --fit gold.fit.json --set specular=0.9,0.6,0.2 --blend auto -o out.binary
  usdbrdf edit asset.usda --material /Looks/gold --set roughness=0.2 --hue specular=+60
  usdbrdf edit asset.usda --material /Looks/gold --reset roughness   # undo one delta
  usdbrdf edit asset.usda --material /Looks/gold --reset             # undo the whole edit
  usdbrdf edit asset.usda                     # the interactive editor in a browser
""",
)
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--model", help="Model to fit and edit (default ggx, or the --fit file's model).")
@click.option("--metric", type=click.Choice(["log", "l2"]), default="log", show_default=True,
              help="Metric of the fit made first when no --fit is given.")
@click.option("--fit", "fit_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="A fit written by `usdbrdf fit -o` (skips fitting).")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="Set a parameter: roughness=0.3, specular=0.9,0.6,0.2.")
@click.option("--hue", multiple=True, metavar="NAME=DEG",
              help="Rotate a colour's hue in degrees: specular=+120.")
@click.option("--saturation", multiple=True, metavar="NAME=D",
              help="Offset a colour's saturation (chroma, relative): diffuse=-0.2.")
@click.option("--lightness", multiple=True, metavar="NAME=D",
              help="Offset a colour's lightness (perceptual): diffuse=+0.1.")
@click.option("--blend", metavar="auto|B",
              help="Blend toward the parametric result: 0 pure differential, 1 parametric, auto.")
@click.option("--transfer", metavar="auto|ratio|additive",
              help="How the edit reaches the measurement (default auto; on a stage: the stored "
                   "one, else auto): additive c + s (rho_edit - rho_fit) clamped at 0, ratio "
                   "c (rho_edit + eps) / (rho_fit + eps), auto the residual scaled by the "
                   "model's change, trusted less where the model changes a lot.")
@click.option("--material", help="Stage only: the Material prim to edit.")
@click.option("--library", type=click.Path(dir_okay=False),
              help="Stage only: a library (`usdbrdf db build`) to make a large edit through "
                   "(without edit flags: the editor's \"through library\" toggle).")
@click.option("--reset", "reset", multiple=True, is_flag=False, flag_value="", metavar="[NAME]",
              help="Stage only: remove the --material's edit from the edits layer; with a "
                   "parameter NAME, only that delta (repeatable).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Edited measured file to write (same format as the input).")
@click.option("--port", type=int, default=0, show_default=True,
              help="Stage without edit flags: the interactive editor's port (0: a free one).")
@click.option("--no-browser", is_flag=True,
              help="Stage without edit flags: print the editor's URL, do not open a browser.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(path, model, metric, fit_file, sets, hue, saturation, lightness, blend, transfer,
            material, library, output, port, no_browser, as_json, reset):
    """Edit the fitted parameters of PATH and write the edited measurement.

    The edit is differential: the change from the fit to the edited fit is transferred onto
    the measurement (--transfer), so the measured detail the model cannot capture stays. On a
    stage the edit is stored as deltas against the fit in the edits layer (publish regenerates
    the table); a stage with no edit flags opens the interactive editor (a local web page with
    sliders and live previews).
    """
    sets_d = parse_assignments(sets, "--set")
    hue_d = parse_assignments(hue, "--hue")
    sat_d = parse_assignments(saturation, "--saturation")
    light_d = parse_assignments(lightness, "--lightness")
    if transfer is not None:
        transfer = check_transfer(transfer)
    if is_stage(path):
        editing = bool(sets_d or hue_d or sat_d or light_d) or blend is not None \
            or transfer is not None
        if reset:
            if editing or library is not None:
                raise click.UsageError("--reset removes an edit; give it without edit flags "
                                       "or --library")
            from .stage import reset_stage_command

            raise SystemExit(reset_stage_command(str(path), material,
                                                 tuple(n for n in reset if n), as_json))
        if not editing and not as_json:
            from ..editor import run_editor

            raise SystemExit(run_editor(str(path), material=material, port=port,
                                        open_browser=not no_browser, library=library))
        from .stage import edit_stage_command

        raise SystemExit(edit_stage_command(str(path), material, model, sets_d, hue_d, sat_d,
                                            light_d, blend, as_json, transfer, library))
    from ..edit import EditSession
    from ..files import sha256_file
    from ..fit import Fit, fit
    from ..measured import load
    from ..models import MODELS

    if reset:
        raise click.UsageError("--reset removes a stored edit of a stage's material; a "
                               "measured file keeps no edit (its source is never modified)")
    if output is None:
        raise OutputError(f"{path}: give -o/--output for the edited file (the source is never "
                          "modified)")
    from ..files import refuse_overwrite

    refuse_overwrite(output, [path, fit_file])
    blend_v = parse_blend(blend)
    measured = load(path)
    if fit_file is not None:
        try:
            f = Fit.from_dict(json.loads(fit_file.read_text()))
        except (ValueError, KeyError, TypeError) as exc:
            raise ParameterValueError(
                f"{fit_file}: not a fit written by `usdbrdf fit -o` ({exc})"
            ) from None
        if model and model != f.model:
            raise ParameterValueError(f"{fit_file}: is a {f.model!r} fit, but --model is {model!r}")
        if f.measured_sha256 and f.measured_sha256 != sha256_file(path):
            raise HashMismatchError(f"{fit_file}: was made on another file than {path} "
                                    "(sha256 differs); refit")
    else:
        f = fit(measured, model=model or "ggx", metric=metric)
    m = MODELS[f.model]
    params = edited_parameters(m, f.params, parse_request(sets_d, hue_d, sat_d, light_d))
    editor = EditSession(measured, m, f.params, transfer=transfer or DEFAULT_TRANSFER,
                         fit_error=f.errors.get("log"))
    clamped = editor.clamped_fraction(params)
    if measured.format == "rgl":  # a lobe edit re-places the samples (brdf_usd.edit)
        from ..edit import edit

        edited = edit(measured, f, params, blend=blend_v, transfer=editor.transfer)
    else:
        edited = editor.apply(params, blend=blend_v)
    edited.save(output)
    from ..physics import verdict

    check = verdict(edited, measured)
    blend_used = blend_v
    if blend_v == "auto":
        from ..edit import auto_blend

        blend_used = auto_blend(clamped)
    report = {
        "input": str(path), "output": str(output), "model": f.model, "metric": f.metric,
        "fit": f.params, "edited": params, "blend": blend_used,
        "transfer": editor.transfer, "clamped_fraction": clamped,
        "plausibility": check.to_dict(),
    }
    if as_json:
        echo_json(report)
    else:
        _echo_report(path, f, params, editor.transfer, blend_used, clamped, output, check)
    if not check.ok:  # written, but implausible: exit 1, as `usdbrdf validate` does
        click.echo(implausible_line(output, edited, m, params, blend_used, check), err=True)
        raise SystemExit(1)


def _echo_report(path, f, params, transfer, blend_used, clamped, output, check) -> None:
    click.echo(f"{path}: {f.model} fit ({f.metric}), edited:")
    for name, value in params.items():
        if value != f.params.get(name):
            click.echo(format_params({name: f.params[name]}) + "  ->  " +
                       format_params({name: value}, indent="").split(None, 1)[1])
    lost = "clamped" if transfer == "additive" else "rescaled by the transfer"
    click.echo(f"  transfer {transfer}, blend {blend_used:.3g}, residual {lost} "
               f"{clamped:.2%}")
    click.echo(f"wrote {output}")
    echo_verdict(check)


def plausible_blend(edited, model, params, blend: float) -> float | None:
    """The least blend that should bring an implausible table's albedo to 1 or below, or None
    when none can (the edited model itself reflects 1 or more there).

    Blending further toward the parametric table is linear in the table, so its albedo is
    ``(1 - x) A + x A_e`` (``A`` the table's per incident angle and channel, ``A_e`` the edited
    model's, :func:`brdf_usd.physics.model_albedo`, which the parametric table follows to
    within the quadrature's error): the least ``x`` that brings every angle and channel to 1,
    below the verdict's :data:`~brdf_usd.physics.ALBEDO_TOLERANCE`, as a blend from the one
    used (``blend + x (1 - blend)``)."""
    import numpy as np

    from ..physics import THETA_I, albedo, model_albedo

    a = albedo(edited, THETA_I)
    a_e = model_albedo(model, params, THETA_I)
    over = np.isfinite(a) & (a > 1.0)
    if not over.any() or (a_e[over] >= 1.0).any():
        return None
    x = float(np.max((a[over] - 1.0) / (a[over] - a_e[over])))
    return min(1.0, blend + x * (1.0 - blend))


def implausible_line(output, edited, model, params, blend: float, check) -> str:
    """The one stderr line of an edit that wrote an implausible table: what is wrong and
    what to do next (the blend that should make it plausible, when one can)."""
    import numpy as np

    from ..physics import ALBEDO_TOLERANCE, model_albedo

    worst = max(check.max_albedo)
    what = (f"albedo up to {worst:.3f} (limit {ALBEDO_TOLERANCE:g})"
            if worst > ALBEDO_TOLERANCE else
            f"reciprocity error {check.reciprocity_error:.3f} (limit "
            f"{check.reciprocity_tolerance:.3g})")
    head = f"usdbrdf: {output} is written but NOT plausible: {what}"
    if worst <= ALBEDO_TOLERANCE:
        return f"{head}; make a smaller edit"
    b = plausible_blend(edited, model, params, float(blend))
    if b is not None:
        b = math.ceil(b * 100.0) / 100.0
        return f"{head}; --blend {b:.2f} should bring it to 1 or below (or try --blend auto)"
    top = float(np.max(model_albedo(model, params, np.radians([0.0, 45.0, 85.0]))))
    return (f"{head}; the edited model itself reflects up to {top:.3f}, so no blend helps: "
            "lower its specular or diffuse")
