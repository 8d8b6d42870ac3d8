"""``usdbrdf bench``: measure the performance figures of docs/benchmarks.md."""

from __future__ import annotations

import click

from .._progress import progress
from .common import echo_json


def method_command(as_json: bool) -> None:
    """``--area method``: the quality figures of :mod:`brdf_usd.benchmarks.method`."""
    import sys

    from ..benchmarks import method

    def note(text: str) -> None:
        if sys.stderr.isatty():
            click.echo(f"  {text}", err=True)

    report = method.run(progress=note)
    if as_json:
        echo_json(report)
    else:
        click.echo(method.markdown(report))


def markdown(results) -> str:
    """Results as the benchmark table of docs/benchmarks.md."""
    rows = [
        "| figure | median | target | naive baseline | speed-up |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in results:
        d = r.to_dict()
        target = "" if d["target_ms"] is None else f"<= {d['target_ms']:g} ms"
        base = "" if d["baseline_ms"] is None else f"{d['baseline_ms']:.4g} ms"
        ratio = "" if d["ratio"] is None else f"{d['ratio']:.3g}x"
        note = f" ({d['note']})" if d["note"] else ""
        median = f"{d['median_ms']:.4g} ms"
        rows.append(f"| {d['name']}{note} | {median} | {target} | {base} | {ratio} |")
    return "\n".join(rows)


@click.command(
    "bench",
    epilog="""\b
Examples:
  usdbrdf bench                       # every figure, as a table
  usdbrdf bench --area edit --repeats 20 --json
  usdbrdf bench --markdown            # rows for docs/benchmarks.md
  usdbrdf bench --area method         # the edit against real sibling materials
  usdbrdf bench --area editor         # slider to screen in headless Chromium
  usdbrdf bench --area library        # library builds (pool, Dask), nearest queries
  usdbrdf bench --area startup        # one-shot processes: first use, first calls, --help
""",
)
@click.option("--area", "areas", multiple=True,
              type=click.Choice(["measured", "fit", "edit", "render", "usd", "editor", "method",
                                 "library", "startup"]),
              help="Only these areas (repeatable); default all timed areas but editor and "
                   "library. 'method': the edit against real sibling measurements "
                   "(../shared/data, a few minutes); 'editor': slider move to new preview in "
                   "headless Chromium (needs chromium, chromedriver and selenium); 'library': "
                   "library builds on 2 cores and a Dask LocalCluster, nearest queries (a "
                   "minute or two); 'startup': fresh processes, first calls and an empty "
                   "kernel cache (a few minutes).")
@click.option("--repeats", type=int, default=7, show_default=True,
              help="Timed runs per figure (the median is reported).")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
@click.option("--markdown", "markdown_", is_flag=True,
              help="Print a markdown table (docs/benchmarks.md).")
def command(areas, repeats, as_json, markdown_):
    """Benchmark fits, edits, previews and publishing: medians and ratios to naive baselines.

    Machines are shared and noisy: compare the ratio against the baseline run in the same
    process rather than absolute times across machines.
    """
    from ..benchmarks import AREAS, cases

    if "method" in areas:
        method_command(as_json)
        areas = tuple(a for a in areas if a != "method")
        if not areas:
            return
    results = []
    selected = cases(tuple(areas) if areas else AREAS)
    for case in progress(selected, total=len(selected), desc="bench"):
        results.extend(case.run(repeats))
    if as_json:
        echo_json([r.to_dict() for r in results])
        return
    if markdown_:
        click.echo(markdown(results))
        return
    for r in results:
        d = r.to_dict()
        verdict = {True: "ok", False: "SLOW", None: ""}[d["ok"]]
        extra = ""
        if d["ratio"] is not None:
            extra = f"  ({d['ratio']:.3g}x vs naive {d['baseline_ms']:.4g} ms)"
        target = "" if d["target_ms"] is None else f" / target {d['target_ms']:g} ms"
        click.echo(f"{d['name']:<48} {d['median_ms']:>10.4g} ms{target} {verdict}{extra}")
        if d["note"]:
            click.echo(f"    {d['note']}")
