"""``usdbrdf db``: the material library, one USD stage of measured materials and their fits
(build, add, list, nearest, edit; convert a JSON folder of an earlier usdbrdf once)."""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import OutputError, ParameterValueError
from .common import echo_json, format_params, is_stage, parse_assignments, parse_value

ANY_PATH = click.Path(path_type=Path)
#: ``--library`` of every db command: the same library the positional LIBRARY names.
LIBRARY_HELP = "The library (a USD stage, e.g. library.usda), instead of the LIBRARY argument."


@click.group(
    "db",
    epilog="""\b
Examples:
  usdbrdf db build measurements/ -o library.usda --model ggx --workers 2
  usdbrdf db add library.usda gold.binary red_plastic.binary --model ggx
  usdbrdf db list library.usda --json
  usdbrdf db nearest library.usda --set roughness=0.2 --of gold --k 2
  usdbrdf db edit library.usda --set roughness=0.15 --k 2 -o glossy.binary
  usdbrdf db convert old_db/ -o library.usda
""",
)
def command() -> None:
    """The material library: one USD stage (library.usda) of measured materials and their fits.

    Every db command takes the library as its LIBRARY argument or as --library. `db edit`
    applies an edit to the material whose fit is nearest to the edited parameters (or to the
    two nearest, blended) instead of stretching one material far from its data.
    """


def _library(option: Path | None, args: tuple[Path, ...], command: str) -> tuple[Path, list]:
    """The library of a db command and its other arguments: ``--library``, else the one
    argument named ``*.usda`` (``.usdc``, ``.usd``), else (``list``, ``nearest``, ``edit``,
    whose one argument is the library) that argument."""
    alone = command in ("list", "nearest", "edit")
    stages = [a for a in args if is_stage(a)]
    if option is not None:
        if stages and (alone or any(a == option for a in stages)):
            raise ParameterValueError(f"db {command}: give the library once, as LIBRARY or "
                                      "as --library")
        if alone and args:
            raise ParameterValueError(f"db {command}: unexpected argument {str(args[0])!r} "
                                      f"beside --library {option}")
        return option, list(args)
    if len(stages) == 1:
        return stages[0], [a for a in args if a is not stages[0]]
    if len(stages) > 1:
        raise ParameterValueError(f"db {command}: {len(stages)} USD files given "
                                  f"({', '.join(map(str, stages))}); give one library")
    if alone and len(args) == 1:
        return args[0], []
    if alone and args:
        raise ParameterValueError(f"db {command}: give one LIBRARY, got {len(args)} arguments")
    if command != "convert" and args and args[0].is_dir():
        from ..usd.library import Library

        Library.open(args[0])  # a JSON folder of an earlier usdbrdf: says how to convert it
    raise ParameterValueError(f"db {command}: give the library: LIBRARY.usda as an argument "
                              "or --library LIBRARY.usda")


def _target(model: str, sets: tuple[str, ...]) -> dict:
    from ..models import MODELS

    m = MODELS[model]
    values = parse_assignments(sets, "--set")
    if not values:
        raise ParameterValueError(f"give at least one --set NAME=VALUE; {m.name} parameters: "
                                  + ", ".join(m.names))
    out = {}
    for name, text in values.items():
        out[m.parameter(name).name] = parse_value(text, name)
    for name, value in out.items():
        m.parameter(name).check(value, m.name)
    return out


@command.command("add", epilog="""\b
Examples:
  usdbrdf db add library.usda gold.binary red_plastic.binary --model ggx --model abc
  usdbrdf db add --library library.usda gold.binary --name gold_paint
""")
@click.argument("args", nargs=-1, required=True, type=ANY_PATH, metavar="[LIBRARY] FILE...")
@click.option("--library", type=ANY_PATH, help=LIBRARY_HELP)
@click.option("--model", "models", multiple=True, default=("ggx",), show_default=True,
              help="Models to fit (repeatable); fits are reused while a file's hash matches.")
@click.option("--metric", type=click.Choice(["log", "l2"]), default="log", show_default=True,
              help="Metric of the fits.")
@click.option("--name", "names", multiple=True,
              help="Material name for each FILE in order (default: made from the file name, "
                   "gold-paint -> gold_paint).")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def add(args, library, models, metric, names, as_json):
    """Add measured FILES to LIBRARY (created if absent), fitting each.

    The library references each file where it lies (relative to the library). A file already
    in it is updated: only what its hash no longer matches is fitted. Safe to run
    concurrently with other adds and builds.
    """
    from ..library.build import add_files
    from ..usd.library import Library

    library, files = _library(library, args, "add")
    if not files:
        raise ParameterValueError("db add: give the measured FILES to add")
    added, report = add_files(library, files, models, metric, names or None)
    if as_json:
        echo_json({"library": str(library), "database": str(library), "added": added,
                   "fitted": report.fitted, "reused": report.reused})
        return
    lib = Library.open(library)
    for name in added:
        click.echo(f"{name}: {', '.join(sorted(lib.entry(name).fits))}")


@command.command("list", epilog="""\b
Examples:
  usdbrdf db list library.usda
  usdbrdf db list --library library.usda --json
""")
@click.argument("args", nargs=-1, type=ANY_PATH, metavar="[LIBRARY]")
@click.option("--library", type=ANY_PATH, help=LIBRARY_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def list_(args, library, as_json):
    """List the materials of LIBRARY with their fits."""
    library, _ = _library(library, args, "list")
    records = _records(library)
    if as_json:
        echo_json({"library": str(library), "database": str(library), "materials": records})
        return
    if not records:
        click.echo(f"{library}: no materials")
    for name, rec in records.items():
        click.echo(f"{name} ({rec['format']}, {rec['file']})")
        for model, f in rec["fits"].items():
            err = f.get("errors", {}).get(f.get("metric"), float("nan"))
            click.echo(f"  {model} ({f['metric']} error {err:.4g})")
            click.echo(format_params(f["params"], indent="    "))


def _records(path: Path) -> dict:
    """The entries of a library as plain records: file, hash, format and fits."""
    from ..usd.library import Library

    lib = Library.open(path)
    return {n: {"file": e.asset, "sha256": e.sha256, "format": e.format,
                "fits": {m: {"metric": f.metric, "params": f.params,
                             "errors": f.errors or {f.metric: f.error}}
                         for m, f in e.fits.items()}}
            for n, e in sorted(lib.entries.items())}


@command.command("build", epilog="""\b
Examples:
  usdbrdf db build measurements/ rgl/ -o library.usda --model ggx --model abc
  usdbrdf db build library.usda measurements/ --workers 2
  usdbrdf db build measurements/ --library library.usda --dask tcp://scheduler:8786
""")
@click.argument("args", nargs=-1, required=True, type=ANY_PATH,
                metavar="[LIBRARY] FOLDER...")
@click.option("--library", "-o", "--output", "library", type=ANY_PATH,
              help="The library to create or update (a USD stage, .usda), instead of the "
                   "LIBRARY argument.")
@click.option("--model", "models", multiple=True, default=("ggx",), show_default=True,
              help="Models to fit (repeatable).")
@click.option("--metric", type=click.Choice(["log", "l2"]), default="log", show_default=True,
              help="Metric of the fits.")
@click.option("--workers", type=click.IntRange(min=1),
              help="Worker processes of the local pool (default: the CPU count).")
@click.option("--dask", metavar="ADDRESS",
              help="Fit on a Dask distributed cluster (scheduler address) instead.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def build(args, library, models, metric, workers, dask, as_json):
    """Build or update LIBRARY from the measured files under FOLDERS.

    Files are found by content (MERL .binary, RGL .bsdf); only new or changed files (by
    SHA-256) are fitted; entries whose file is gone are dropped. Safe to run concurrently.
    """
    from ..library.build import build_library

    library, folders = _library(library, args, "build")
    if not folders:
        raise ParameterValueError("db build: give the FOLDERS of measured files")
    if workers is not None and dask is not None:
        raise ParameterValueError("give --workers or --dask, not both")
    report = build_library(folders, library, models, metric, workers=workers, dask=dask)
    if as_json:
        echo_json(report.to_dict())
        return
    for name in report.fitted:
        click.echo(f"{name}: fitted in {report.seconds[name]:.2f} s")
    for name in report.removed:
        click.echo(f"{name}: dropped (its file is gone)")
    click.echo(f"{library}: {len(report.fitted)} fitted, {len(report.reused)} unchanged, "
               f"{len(report.removed)} dropped in {report.wall:.1f} s")


@command.command("nearest", epilog="""\b
Examples:
  usdbrdf db nearest library.usda --set roughness=0.2 --set specular=0.9,0.6,0.2 --k 2
  usdbrdf db nearest --library library.usda --set roughness=0.2 --of gold
""")
@click.argument("args", nargs=-1, type=ANY_PATH, metavar="[LIBRARY]")
@click.option("--library", type=ANY_PATH, help=LIBRARY_HELP)
@click.option("--model", default="ggx", show_default=True, help="Model whose fits are compared.")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="Target parameter (repeatable); the others: --of's fit, else the median.")
@click.option("--of", "of", metavar="MATERIAL",
              help="The query is an edit of this material: parameters not set are its fit's.")
@click.option("--k", type=click.IntRange(min=1), default=2, show_default=True,
              help="Number of neighbours.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def nearest(args, library, model, sets, of, k, as_json):
    """The materials of LIBRARY whose fits are nearest to the given parameters.

    Every parameter of the model is compared, in its own normalised space (log roughness,
    Oklab colours); those not given with --set are the --of material's, else the median.
    """
    from ..usd.library import Library

    library, _ = _library(library, args, "nearest")
    target = _target(model, sets)
    lib = Library.open(library)
    base = lib.entry(of).fit(model).params if of else None
    near = lib.nearest(model, target, k=k, base=base)
    if as_json:
        echo_json({"library": str(library), "database": str(library), "model": model,
                   "target": target, "of": of,
                   "nearest": [{"name": n, "distance": d} for n, d in near]})
        return
    for n, d in near:
        click.echo(f"{n}  {d:.4g}")


@command.command("edit", epilog="""\b
Examples:
  usdbrdf db edit library.usda --set roughness=0.15 --k 2 -o glossy.binary
  usdbrdf db edit --library library.usda --model abc --set roughness=0.15 -o glossy.binary
""")
@click.argument("args", nargs=-1, type=ANY_PATH, metavar="[LIBRARY]")
@click.option("--library", type=ANY_PATH, help=LIBRARY_HELP)
@click.option("--model", default="ggx", show_default=True, help="Model to compare and edit.")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="Edited parameter (repeatable); the others keep the chosen fit's values.")
@click.option("--k", type=click.IntRange(1, 2), default=1, show_default=True,
              help="1: edit the nearest material; 2: blend the two nearest.")
@click.option("--blend", metavar="auto|B",
              help="Large-edit blend of each edit: 0 differential (default), 1 parametric, auto.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Edited measured file to write.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def edit(args, library, model, sets, k, blend, output, as_json):
    """Edit through LIBRARY (large edits): apply the edit to the nearest material(s)."""
    from ..files import same_file
    from ..usd.large_edit import edit_nearest
    from ..usd.library import Library
    from .common import parse_blend

    library, _ = _library(library, args, "edit")
    if output is None:
        raise OutputError("give -o/--output for the edited file (library files are never "
                          "modified)")
    lib = Library.open(library)
    stored = [library] + [e.file for e in lib.entries.values() if e.file is not None]
    if any(same_file(output, p) for p in stored):
        raise OutputError(f"{output}: is a file of the library {library}; write the edit "
                          "elsewhere")
    target = _target(model, sets)
    blend_v = parse_blend(blend)
    near = lib.nearest(model, target, k=k)
    result = edit_nearest(lib, model, target, k=k, blend=blend_v)
    result.save(output)
    if as_json:
        echo_json({"library": str(library), "database": str(library), "model": model,
                   "target": target, "output": str(output),
                   "materials": [{"name": n, "distance": d} for n, d in near]})
        return
    click.echo("edited " + ", ".join(f"{n} (distance {d:.3g})" for n, d in near))
    click.echo(f"wrote {output}")


@command.command("convert", epilog="""\b
Examples:
  usdbrdf db convert old_db/ -o library.usda
  usdbrdf db convert old_db/ library.usda
""")
@click.argument("args", nargs=-1, required=True, type=ANY_PATH, metavar="FOLDER [LIBRARY]")
@click.option("--library", "-o", "--output", "library", type=ANY_PATH,
              help="The library to create or add to (a USD stage, .usda), instead of the "
                   "LIBRARY argument.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def convert(args, library, as_json):
    """Convert a JSON material FOLDER of an earlier usdbrdf into LIBRARY, once.

    FOLDER is what `usdbrdf db add DIR` made before the library was a stage (its index.json).
    The library references the folder's measured files where they lie (keep them there) and
    takes the fits its index.json stored; the folder itself is not modified. A name that is no
    USD prim name is made one (gold-paint -> gold_paint; the file's stem still finds it).
    """
    from ..library.convert import convert_json

    library, folders = _library(library, args, "convert")
    if len(folders) != 1:
        raise ParameterValueError(f"db convert: give one JSON material FOLDER, got "
                                  f"{len(folders)}")
    names = convert_json(folders[0], library)
    if as_json:
        echo_json({"library": str(library), "folder": str(folders[0]), "materials": names})
        return
    for old, new in names.items():
        click.echo(f"{old}: {new}" if old != new else old)
    click.echo(f"{library}: {len(names)} material(s) converted from {folders[0]}")
