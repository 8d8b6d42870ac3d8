"""``usdbrdf preview``: GLSL previews of measured, fitted and edited materials (EGL)."""

from __future__ import annotations

from pathlib import Path

import click

from .._progress import progress
from .common import echo_json, is_stage, parse_assignments, parse_value

#: brdf_usd.render.environment.DEFAULT_SAMPLES (not imported: the CLI starts without numpy).
DEFAULT_SAMPLES = 256


@click.command(
    "preview",
    epilog="""\b
Examples:
  usdbrdf preview gold.binary -o gold.png --size 512 --exposure 0.5
  usdbrdf preview gold.binary -o gold.png --set roughness=0.15   # the edit, shader-side
  usdbrdf preview gold.binary -o sheet.png --sheet --model abc    # measured|fit|edited|...
  usdbrdf preview asset.usda -o looks.png --sheet                 # one row per material
  usdbrdf preview asset.usda -o gold.png --material /Asset/Looks/gold --env stage.exr
  usdbrdf preview gold.binary -o gold.png --lights rig            # key/fill/rim lights
""",
)
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="PNG to write; the linear EXR master goes beside it as NAME.preview.exr "
                   "(so that a reference NAME.exr is never overwritten).")
@click.option("--size", type=click.IntRange(8, 4096), default=512, show_default=True,
              help="Image size in pixels (per tile for --sheet).")
@click.option("--lights", "light_set", type=click.Choice(["studio", "rig"]), default="studio",
              show_default=True,
              help="studio: the built-in procedural studio environment; rig: three directional "
                   "lights (key, fill, rim).")
@click.option("--env", "env", type=click.Path(path_type=Path),
              help="Light with this lat-long environment map (EXR/HDR) instead.")
@click.option("--env-samples", type=click.IntRange(1, 65536), default=DEFAULT_SAMPLES,
              show_default=True,
              help="Samples per pixel of an environment (each one from the map and one from the "
                   "BRDF, weighted by multiple importance sampling).")
@click.option("--sheet", is_flag=True,
              help="Contact sheet: measured | analytic fit | edited measured | edited analytic "
                   "| |residual|, one row per material; also writes <out>_slices.png.")
@click.option("--material", help="Stage only: preview just this Material prim.")
@click.option("--model", default=None,
              help="Analytic model of the fit (file: default ggx; stage: the edit's model).")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="Edited parameter for a file's preview (repeatable); colours as r,g,b.")
@click.option("--transfer", metavar="auto|ratio|additive", default=None,
              help="File: how the --set edit reaches the measurement (default auto).")
@click.option("--residual", type=click.Choice(["edit", "fit"]), default="edit",
              show_default=True,
              help="--sheet: the residual column, the edit's |rho(p_edit) - rho(p_fit)| (as the "
                   "paper's Figure 1) or the fit's |measured - fit|.")
@click.option("--reference", type=click.Choice(["mitsuba"]), default=None,
              help="--sheet: add the measured and edited tables path-traced in Mitsuba 3 under "
                   "the same lights (the extra brdf_usd[mitsuba]).")
@click.option("--blend", type=click.FloatRange(0.0, 1.0), default=None,
              help="Blend of the edit toward the edited analytic model (file: default 0).")
@click.option("--exposure", type=float, default=0.0, show_default=True,
              help="Exposure of the PNG in stops (the EXR stays linear as rendered).")
@click.option("--json", "as_json", is_flag=True, help="Print the written files as JSON.")
def command(path, output, size, light_set, env, env_samples, sheet, material, model, sets, transfer,
            residual, reference, blend, exposure, as_json):
    """Render previews of PATH (a MERL .binary, an RGL .bsdf, or a USD stage) to OUTPUT.

    A lookdev sphere in the built-in studio environment (or --env, or the key/fill/rim rig
    with --lights rig) on a neutral background,
    rendered by GLSL on a headless EGL context. A file shows its measurement (or, with --set,
    its differential edit against a fit made here); a stage shows each measured Material as
    edited (fit + stored deltas), its fit taken from the stage (or made here if it has none).
    """
    if reference is not None:
        if not sheet:
            raise click.UsageError("--reference adds columns to a contact sheet: give --sheet")
        from ..render.mitsuba import import_mitsuba

        import_mitsuba()  # a missing extra is one line before any work
    inputs = [path, env]
    _refuse_inputs(output, inputs)  # before anything is read
    scene = _scene(light_set, env, env_samples)
    from ..edit.transfer import DEFAULT_TRANSFER, check_transfer

    transfer = check_transfer(transfer) if transfer is not None else DEFAULT_TRANSFER
    rows = _stage_rows(path, material, model, inputs) if is_stage(path) else _file_rows(
        path, model, sets, blend, need_fit=sheet or bool(sets), transfer=transfer)
    written = _write(rows, output, size, exposure, scene, sheet, residual, reference, inputs)
    if as_json:
        echo_json({"written": [str(p) for p in written]})
    else:
        for p in written:
            click.echo(str(p))


def _refuse_inputs(output: Path, inputs: list) -> None:
    """An image of ``output`` (the PNG and its EXR :func:`master`) that is an input (a link
    or hard link to one too) is refused: -o may replace an earlier output, never an input."""
    from ..files import refuse_overwrite

    png = output if output.suffix.lower() == ".png" else output.with_suffix(".png")
    for out in (output, png, master(png)):
        refuse_overwrite(out, inputs)


def _scene(light_set: str, env: Path | None, samples: int):
    """The scene of the options: a user map, the studio or the rig."""
    from ..render.environment import Environment, studio
    from ..render.scene import Scene, read_environment

    if env is not None:
        return Scene(environment=Environment(read_environment(env), env.name, samples))
    if light_set == "studio":
        return Scene(environment=studio(samples))
    return Scene()


def _file_rows(path: Path, model: str | None, sets, blend, need_fit: bool, transfer: str):
    from ..measured import load
    from ..render.shading import get_model
    from ..render.sheet import SheetRow

    measured = load(path)
    model = model or "ggx"
    m = get_model(model)
    name = path.stem
    if not need_fit:
        return [SheetRow(name, measured, model, m.defaults(), None)]
    from ..fit import fit

    f = fit(measured, model=model)
    edits = {k: parse_value(v, k) for k, v in parse_assignments(tuple(sets)).items()}
    edited = m.check(edits, base=f.params) if edits else None
    return [SheetRow(name, measured, model, f.params, edited, float(blend or 0.0), transfer,
                     f.errors.get("log"))]


def _stage_rows(path: Path, material: str | None, model: str | None, inputs: list):
    """One row per measured Material: the stage's fit and edit (through brdf_usd.usd); the
    stage's layers and measured files are added to ``inputs``."""
    from ..edit.transfer import DEFAULT_TRANSFER
    from ..errors import StageError
    from ..measured import load
    from ..render.sheet import SheetRow
    from ..usd.read import current_fit, log_error, resolve_edit
    from ..usd.stage import open_stage, select_materials

    stage = open_stage(path)
    materials = select_materials(stage, material)
    inputs += [layer.realPath for layer in stage.GetUsedLayers() if layer.realPath]
    inputs += [mat.require_file() for mat in materials]
    rows = []
    for mat in materials:
        measured = load(mat.require_file())
        try:
            if model is None:
                base, edit, params = resolve_edit(mat)
            else:
                base, edit, params = current_fit(mat, model), None, None
            fit_model, fit_params, fit_error = base.model, dict(base.params), log_error(base)
        except StageError:  # no fit on the stage: fit here, write nothing
            from ..fit import fit

            f = fit(measured, model=model or "ggx")
            edit, params, fit_model, fit_params = None, None, f.model, dict(f.params)
            fit_error = f.errors.get("log")
        rows.append(SheetRow(
            mat.path, measured, fit_model, fit_params, params,
            edit.blend_value if edit is not None else 0.0,
            edit.transfer if edit is not None else DEFAULT_TRANSFER, fit_error))
    return rows


def master(png: Path) -> Path:
    """The EXR master of a preview PNG: ``NAME.preview.exr`` beside ``NAME.png``."""
    return png.with_name(f"{png.stem}.preview.exr")


def _outputs(rows, output: Path, sheet: bool) -> list[Path]:
    """The PNGs the command writes (each with its :func:`master`): one per row, or the sheet
    and its slices."""
    if output.suffix.lower() != ".png":
        output = output.with_suffix(".png")
    if sheet:
        return [output, output.with_name(output.stem + "_slices.png")]
    if len(rows) == 1:
        return [output]
    return [output.with_name(f"{output.stem}_{row.name.strip('/').replace('/', '_')}.png")
            for row in rows]


def _write(rows, output: Path, size: int, exposure: float, scene, sheet: bool,
           residual: str = "edit", reference: str | None = None,
           inputs: tuple | list = ()) -> list[Path]:
    from ..render.images import write_image_pair
    from ..render.previews import Renderer, Shading
    from ..render.sheet import contact_sheet, slice_sheet

    pngs = _outputs(rows, output, sheet)
    for out in pngs:  # the rows' own outputs too (a stage's materials), before rendering
        _refuse_inputs(out, list(inputs))
    renderer = Renderer(size, scene=scene)
    try:
        if sheet:
            image, meta = contact_sheet(rows, size, exposure, scene, renderer=renderer,
                                        residual=residual, reference=reference)
            written = list(write_image_pair(pngs[0], image, 0.0, meta, master(pngs[0])))
            slices, smeta = slice_sheet(rows, residual=residual)
            written += list(write_image_pair(pngs[1], slices, 0.0, smeta, master(pngs[1])))
            return written
        written = []
        for row, out in progress(list(zip(rows, pngs, strict=True)), len(rows), "preview"):
            if row.edited_params is not None:
                shading = row.shadings()[2]  # the table edit's transfer, eps and tau
            else:
                shading = Shading("measured", row.model, None, None, 0.0, row.measured)
            meta = {"material": row.name, "shade": shading.shade, "model": row.model,
                    "params": {"fit": row.fit_params, "edited": row.edited_params,
                               "blend": shading.blend, "transfer": row.transfer},
                    "renderer": renderer.device}
            written += list(write_image_pair(out, renderer.render(shading), exposure, meta,
                                             master(out)))
        return written
    finally:
        renderer.release()
