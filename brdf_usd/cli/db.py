"""``usdbrdf db``: a library of measured materials and their fits (build, add, list, nearest,
edit)."""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import OutputError
from .common import echo_json, format_params, parse_assignments, parse_value

DB_PATH = click.Path(file_okay=False, path_type=Path)


@click.group(
    "db",
    epilog="""\b
Examples:
  usdbrdf db build measurements/ -o library.usda --model ggx --workers 2
  usdbrdf db nearest --library library.usda --set roughness=0.2 --k 2
  usdbrdf db add lib gold.binary red_plastic.binary --model ggx
  usdbrdf db list lib --json
  usdbrdf db nearest lib --model ggx --set roughness=0.2 --k 2
  usdbrdf db edit lib --model ggx --set roughness=0.15 --k 2 -o glossy.binary
""",
)
def command() -> None:
    """A folder of measured materials with their fits: nearest neighbours and large edits.

    `db edit` applies an edit to the material whose fit is nearest to the edited parameters
    (or to the two nearest, blended) instead of stretching one material far from its data.
    """


def _target(model: str, sets: tuple[str, ...]) -> dict:
    from ..errors import ParameterValueError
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
Example:
  usdbrdf db add lib gold.binary red_plastic.binary --model ggx --model abc
""")
@click.argument("db", type=DB_PATH)
@click.argument("files", nargs=-1, required=True,
                type=click.Path(dir_okay=False, path_type=Path))
@click.option("--model", "models", multiple=True, default=("ggx",), show_default=True,
              help="Models to fit (repeatable); fits are reused while a file's hash matches.")
@click.option("--metric", type=click.Choice(["log", "l2"]), default="log", show_default=True,
              help="Metric of the fits.")
@click.option("--name", "names", multiple=True,
              help="Material name for each FILE in order (default: the file name's stem).")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def add(db, files, models, metric, names, as_json):
    """Add measured FILES to the database DB (created if absent), fitting each."""
    from .._progress import progress
    from ..database import Database
    from ..errors import ParameterValueError
    from ..measured import load
    from ..models import MODELS

    if names and len(names) != len(files):
        raise ParameterValueError(f"--name given {len(names)} times for {len(files)} files; "
                                  "give one per file or none")
    for m in models:
        MODELS[m]  # unknown model: error before any work
    for f in files:
        load(f)  # every file readable before the database changes
    database = Database.open(db, create=True)
    added = []
    for i, f in enumerate(progress(files, total=len(files), desc="fitting")):
        added.append(database.add(f, name=names[i] if names else None, models=models,
                                  metric=metric))
    if as_json:
        echo_json({"database": str(db), "added": added})
        return
    for name in added:
        click.echo(f"{name}: {', '.join(database.models(name))}")


@command.command("list", epilog="""\b
Examples:
  usdbrdf db list lib --json
  usdbrdf db list library.usda
""")
@click.argument("db", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def list_(db, as_json):
    """List the materials of DB (a database folder or a USD library) with their fits."""
    from .common import is_stage

    if is_stage(db):
        records = _library_records(db)
    else:
        from ..database import Database

        database = Database.open(db)
        records = {name: database.entry(name) for name in database.names}
    if as_json:
        echo_json({"database": str(db), "materials": records})
        return
    if not records:
        click.echo(f"{db}: no materials")
    for name, rec in records.items():
        click.echo(f"{name} ({rec['format']}, {rec['file']})")
        for model, f in rec["fits"].items():
            err = f.get("errors", {}).get(f.get("metric"), float("nan"))
            click.echo(f"  {model} ({f['metric']} error {err:.4g})")
            click.echo(format_params(f["params"], indent="    "))


def _library_records(path: Path) -> dict:
    """The entries of a USD library in the shape of a database's index records."""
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
  usdbrdf db build measurements/ -o library.usda --dask tcp://scheduler:8786
""")
@click.argument("folders", nargs=-1, required=True,
                type=click.Path(file_okay=False, path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="The library stage to create or update (.usda).")
@click.option("--model", "models", multiple=True, default=("ggx",), show_default=True,
              help="Models to fit (repeatable).")
@click.option("--metric", type=click.Choice(["log", "l2"]), default="log", show_default=True,
              help="Metric of the fits.")
@click.option("--workers", type=click.IntRange(min=1),
              help="Worker processes of the local pool (default: the CPU count).")
@click.option("--dask", metavar="ADDRESS",
              help="Fit on a Dask distributed cluster (scheduler address) instead.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def build(folders, output, models, metric, workers, dask, as_json):
    """Build or update the USD library OUTPUT from the measured files under FOLDERS.

    Files are found by content (MERL .binary, RGL .bsdf); only new or changed files (by
    SHA-256) are fitted; entries whose file is gone are dropped. Safe to run concurrently.
    """
    from ..usd.library import build_library

    if workers is not None and dask is not None:
        from ..errors import ParameterValueError

        raise ParameterValueError("give --workers or --dask, not both")
    report = build_library(folders, output, models, metric, workers=workers, dask=dask)
    if as_json:
        echo_json(report.to_dict())
        return
    for name in report.fitted:
        click.echo(f"{name}: fitted in {report.seconds[name]:.2f} s")
    for name in report.removed:
        click.echo(f"{name}: dropped (its file is gone)")
    click.echo(f"{output}: {len(report.fitted)} fitted, {len(report.reused)} unchanged, "
               f"{len(report.removed)} dropped in {report.wall:.1f} s")


@command.command("nearest", epilog="""\b
Examples:
  usdbrdf db nearest lib --model ggx --set roughness=0.2 --set specular=0.9,0.6,0.2 --k 2
  usdbrdf db nearest --library library.usda --set roughness=0.2 --of gold
""")
@click.argument("db", type=DB_PATH, required=False)
@click.option("--library", type=click.Path(dir_okay=False, path_type=Path),
              help="A USD library built by `usdbrdf db build` (instead of DB).")
@click.option("--model", default="ggx", show_default=True, help="Model whose fits are compared.")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="Target parameter (repeatable); the others: --of's fit, else the median.")
@click.option("--of", "of", metavar="MATERIAL",
              help="The query is an edit of this material: parameters not set are its fit's.")
@click.option("--k", type=click.IntRange(min=1), default=2, show_default=True,
              help="Number of neighbours.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def nearest(db, library, model, sets, of, k, as_json):
    """The materials of DB (or --library) whose fits are nearest to the given parameters.

    Every parameter of the model is compared, in its own normalised space (log roughness,
    Oklab colours); those not given with --set are the --of material's, else the median.
    """
    from ..errors import ParameterValueError

    if (db is None) == (library is None):
        raise ParameterValueError("give a database folder DB or --library FILE (one of them)")
    target = _target(model, sets)
    if library is not None:
        from ..usd.library import Library

        lib = Library.open(library)
        base = lib.entry(of).fit(model).params if of else None
        near = lib.nearest(model, target, k=k, base=base)
    else:
        from ..database import Database

        database = Database.open(db)
        base = database.fit(of, model).params if of else None
        near = database.nearest(model, target, k=k, base=base)
    if as_json:
        echo_json({"database": str(db or library), "model": model, "target": target,
                   "of": of, "nearest": [{"name": n, "distance": d} for n, d in near]})
        return
    for n, d in near:
        click.echo(f"{n}  {d:.4g}")


@command.command("edit", epilog="""\b
Example:
  usdbrdf db edit lib --model ggx --set roughness=0.15 --k 2 -o glossy.binary
""")
@click.argument("db", type=DB_PATH)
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
def edit(db, model, sets, k, blend, output, as_json):
    """Edit through DB (large edits): apply the edit to the nearest material(s)."""
    from ..database import Database, edit_nearest
    from .common import parse_blend

    if output is None:
        raise OutputError("give -o/--output for the edited file (library files are never "
                          "modified)")
    database = Database.open(db)
    from ..files import same_file

    stored = [database.path(n) for n in database.names] + [Path(db) / "index.json"]
    if any(same_file(output, p) for p in stored):
        raise OutputError(f"{output}: is a file of the database {db}; write the edit elsewhere")
    target = _target(model, sets)
    blend_v = parse_blend(blend)
    near = database.nearest(model, target, k=k)
    result = edit_nearest(database, model, target, k=k, blend=blend_v)
    result.save(output)
    if as_json:
        echo_json({"database": str(db), "model": model, "target": target, "output": str(output),
                   "materials": [{"name": n, "distance": d} for n, d in near]})
        return
    click.echo("edited " + ", ".join(f"{n} (distance {d:.3g})" for n, d in near))
    click.echo(f"wrote {output}")
