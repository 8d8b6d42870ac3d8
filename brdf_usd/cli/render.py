"""``usdbrdf render``: a path-traced reference of a measured file on the lookdev sphere."""

from __future__ import annotations

from pathlib import Path

import click

from .common import echo_json, is_stage

ENGINES = ("mitsuba",)


@click.command(
    "render",
    epilog="""\b
Examples:
  usdbrdf render gold.binary --engine mitsuba -o gold.exr        # MERL: via a temporary RGL
  usdbrdf render chm_orange_rgb.bsdf --engine mitsuba -o orange.exr --size 512 --spp 64
  usdbrdf render asset.usda --material /Asset/Looks/gold -o gold.exr   # a stage's material
""",
)
@click.argument("path", metavar="FILE|STAGE", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--material", help="Stage: the Material prim to render (needed when the stage "
                                 "has more than one measured material).")
@click.option("--engine", type=click.Choice(ENGINES), default="mitsuba", show_default=True,
              help="Renderer (Mitsuba 3, the extra brdf_usd[mitsuba]).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Linear EXR to write (atomically).")
@click.option("--size", type=click.IntRange(8, 4096), default=256, show_default=True,
              help="Image size in pixels.")
@click.option("--spp", type=click.IntRange(1, 65536), default=None,
              help="Samples per pixel (per light). Default: adaptive, passes of 16 until the "
                   "grain left is under 4% (at most 1024), with a progress bar.")
@click.option("--lights", "light_set", type=click.Choice(["studio", "rig"]), default="studio",
              show_default=True,
              help="As usdbrdf preview: the built-in studio environment or the three-light rig.")
@click.option("--env", "env", type=click.Path(path_type=Path),
              help="Light with this lat-long environment map (EXR/HDR) instead.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(path, material, engine, output, size, spp, light_set, env, as_json):
    """Path-trace the measured FILE (MERL or RGL), or the measured file of a STAGE's Material,
    on the GLSL preview's sphere and camera, under its lights (the studio, a map or the rig),
    with Mitsuba 3's measured BSDF; write linear radiance to an EXR.

    A MERL table is written as a temporary RGL tensor file first (usdbrdf convert does the
    same). Pixels off the sphere are 0.
    """
    import time

    from ..errors import OutputError
    from ..measured import load
    from ..render.mitsuba import import_mitsuba, render

    if output.suffix.lower() != ".exr":
        raise OutputError(f"{output}: the reference is linear radiance; name an .exr file")
    from ..files import refuse_overwrite

    refuse_overwrite(output, [path, env])  # before anything is read
    import_mitsuba()  # a missing extra is one line before any work
    t0 = time.perf_counter()
    source = path
    if is_stage(path):
        source = _stage_file(path, material)
        refuse_overwrite(output, [source])
    elif material:
        raise OutputError(f"{path}: --material needs a USD stage, not a measured file")
    from .preview import _scene

    scene = _scene(light_set, env, 1)  # the map (its samples are the preview's, not Mitsuba's)
    measured = load(source)
    taken: dict = {}
    image = render(measured, size, scene=scene, spp=spp, info=taken, desc="mitsuba render")
    from ..render.images import write_exr

    lights = str(env) if env is not None else light_set
    write_exr(output, image, {"engine": engine, "source": str(source), "spp": taken["spp"],
                              "lights": lights})
    info = {"input": str(path), "measured": str(source), "output": str(output),
            "engine": engine, "size": size, "spp": taken["spp"], "noise": taken["noise"],
            "lights": lights, "seconds": time.perf_counter() - t0}
    if as_json:
        echo_json(info)
        return
    grain = "" if taken["noise"] is None else f" (grain left {100 * taken['noise']:.1f}%)"
    click.echo(f"{output}: {engine} {size}x{size}, {taken['spp']} spp{grain} of {path}, "
               f"{info['seconds']:.2f} s")


def _stage_file(path: Path, material: str | None) -> Path:
    """The measured file of the stage's Material ``material`` (or of its only one)."""
    from ..errors import StageError
    from ..usd.stage import open_stage, select_materials

    materials = select_materials(open_stage(path), material)
    if len(materials) > 1:
        raise StageError(f"{path}: {len(materials)} measured materials; choose one with "
                         f"--material ({', '.join(m.path for m in materials)})")
    return materials[0].require_file()
