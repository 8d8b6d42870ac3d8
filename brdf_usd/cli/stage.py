"""Stage commands behind ``usdbrdf fit|edit|inspect|validate``: :mod:`brdf_usd.usd.ops`, printed.

Each function prints its own output (text, or JSON with ``as_json``) and returns the exit code;
bad input raises a :class:`~brdf_usd.errors.BrdfUsdError` subclass (one line, exit 2).
"""

from __future__ import annotations

import click

from ..usd import ops
from .common import (
    echo_json,
    echo_verdict,
    format_params,
    parse_blend,
    parse_request,
)


def fit_stage_command(stage_path: str, models: list[str], metric: str, force: bool,
                      material: str | None, as_json: bool) -> int:
    """Fit every measured material (or ``material``) of a stage; cached fits are reused."""
    records = ops.fit_stage(stage_path, models or [ops.DEFAULT_MODEL], metric, force=force,
                            material=material)
    if as_json:
        echo_json([r.to_dict() for r in records])
        return 0
    for r in records:
        how = "reused (file unchanged)" if r.reused else "fitted"
        error = f"{r.fit.error:.5g}" if r.fit.error is not None else "?"
        click.echo(f"{r.material}: {r.model} {how}, {r.fit.metric} error {error}")
        click.echo(format_params(r.fit.params))
    return 0


def edit_stage_command(stage_path: str, material: str | None, model: str | None,
                       sets: dict[str, str], hue: dict[str, str], saturation: dict[str, str],
                       lightness: dict[str, str], blend: str | None, as_json: bool,
                       transfer: str | None = None, library: str | None = None) -> int:
    """Store an edit of one material as deltas against its fit, in the stage's edits layer.

    The flags' text is parsed to numbers here; :func:`brdf_usd.usd.ops.edit_stage` takes
    numbers."""
    req = parse_request(sets, hue, saturation, lightness)
    r = ops.edit_stage(stage_path, material, model, req["set"], req["hue"], req["saturation"],
                       req["lightness"], None if blend is None else parse_blend(blend), transfer,
                       library)
    check = ops.material_verdict(stage_path, r.material)
    if as_json:
        echo_json({**r.to_dict(), "plausibility": check.to_dict()})
        return 0
    click.echo(f"{r.material}: {r.model} edit stored as deltas (transfer {r.transfer}, "
               f"blend {r.blend})")
    for name, delta in r.deltas.items():
        if isinstance(delta, tuple):
            text = ", ".join(f"{v:+.4g}" for v in delta)
        else:
            text = f"{delta:+.4g}"
        click.echo(f"  delta {name:<10} {text}")
    if library is not None:
        choice = r.extra.get("library")
        if choice is None:
            click.echo(f"  library {library}: the original is the nearest; edit applied to it")
        else:
            parts = [f"{c['name']} ({c['weight']:.3g})" for c in choice["materials"]]
            click.echo(f"  library {library}: transfer applied to " + ", ".join(parts)
                       + f" and the original ({choice['original_weight']:.3g})")
    click.echo("  edited parameters:")
    click.echo(format_params(r.edited_params, indent="    "))
    echo_verdict(check, "the edited measurement (as publish will write it)")
    if check.ok:
        click.echo(f"run `usdbrdf publish {stage_path}` to regenerate the edited table")
    else:
        changed = [n for part in ("set", "hue", "saturation", "lightness") for n in req[part]]
        echo_next_steps(stage_path, r, list(dict.fromkeys(changed)))
    return 0


def echo_next_steps(stage_path: str, r, changed: list[str]) -> None:
    """After an edit the verdict fails: publish will refuse it; how to undo it, and the
    automatic blend toward the analytic result when that makes it plausible (one more
    verdict, 1-2 s)."""
    where = f"usdbrdf edit {stage_path} --material {r.material}"
    steps = []
    if r.blend != "auto" and ops.material_verdict(stage_path, r.material, blend="auto").ok:
        steps.append((f"{where} --blend auto", "plausible with the automatic blend"))
    if changed and set(changed) != set(r.deltas):
        steps.append((f"{where} " + " ".join(f"--reset {n}" for n in changed),
                      "back to the fit for " + ", ".join(changed)))
    steps.append((f"{where} --reset", "remove the whole edit"))
    click.echo("publish will refuse this edit; next:")
    width = max(len(cmd) for cmd, _ in steps)
    for cmd, why in steps:
        click.echo(f"  {cmd:<{width}}  # {why}")


def reset_stage_command(stage_path: str, material: str | None, names: tuple[str, ...],
                        as_json: bool) -> int:
    """Remove a material's edit (or the deltas of ``names``) from the edits layer."""
    r = ops.reset_edit(stage_path, material, names)
    label = material or (r.material if r is not None else "the material")
    if as_json:
        echo_json({"material": label, "reset": list(names) or "all",
                   "edit": r.to_dict() if r is not None else None})
        return 0
    if r is None:
        click.echo(f"{label}: edit removed from the edits layer (the material is unedited)")
    else:
        click.echo(f"{r.material}: removed the delta(s) of {', '.join(names)}; the edit keeps "
                   + ", ".join(r.deltas))
        click.echo("  edited parameters:")
        click.echo(format_params(r.edited_params, indent="    "))
        echo_verdict(ops.material_verdict(stage_path, r.material),
                     "the edited measurement (as publish will write it)")
    click.echo(f"run `usdbrdf publish {stage_path}` to publish the change")
    return 0


def inspect_stage_command(stage_path: str, as_json: bool) -> int:
    """Describe the measured materials of a stage: files, fits, edits, published state."""
    info = ops.describe_stage(stage_path)
    if as_json:
        echo_json(info)
        return 0
    click.echo(f"{info['stage']}: {len(info['materials'])} measured material(s); edits layer "
               f"{info['edits_layer'] or '(none yet)'}")
    for m in info["materials"]:
        state = "ok" if m["sha256"] else "MISSING"
        if m["sha256"] and m["recorded_sha256"] and m["sha256"] != m["recorded_sha256"]:
            state = "CHANGED since fit"
        click.echo(f"{m['path']}  {m['format']}  {m['file']} ({state})")
        for model, f in m["fits"].items():
            current = "" if f["current"] else "  [stale: refit]"
            error = f"{f['error']:.5g}" if f["error"] is not None else "?"
            click.echo(f"  fit {model} ({f['metric']} error {error}){current}")
            click.echo(format_params(f["params"], indent="    "))
        e = m["edit"]
        if e:
            click.echo(f"  edit {e['model']} (blend {e['blend']}): "
                       + ", ".join(f"{k}={v}" for k, v in e["deltas"].items()))
            if "problem" in e:
                click.echo(f"    problem: {e['problem']}")
        p = m["published"]
        click.echo(f"  published {p['file']} ({'resolves' if p['resolved'] else 'MISSING'})"
                   if p else "  not published")
    return 0


def validate_stage_command(stage_path: str, as_json: bool) -> int:
    """Check schema, files and hashes, bounds and plausibility; exit 1 on any problem."""
    result = ops.validate_stage(stage_path)
    if as_json:
        echo_json(result)
        return 0 if result["ok"] else 1
    for path, problems in result["materials"].items():
        if problems:
            for p in problems:
                click.echo(f"FAIL {p}")
        else:
            click.echo(f"ok   {path}")
    click.echo("stage is valid" if result["ok"] else "stage has problems")
    return 0 if result["ok"] else 1
