"""Benchmarks of the USD pipeline: publish of a 10-material stage, an unchanged republish of a
50-material stage with previews, and ``import brdf_usd``.

The stage is the demo layout (a shot referencing a looks layer, geometry as a payload) with 10
full MERL tables (35 MB each) in a temporary folder: one synthetic table
(:func:`brdf_usd.measured.synthetic.synthetic_merl`) and nine scaled copies of it, so each
has its own content and hash. Fits are cached on the stage: the first table is fitted once and
the others get that fit with colours scaled like the table (a publish benchmark, not a fit one).
Every material carries an edit (specular hue +30 degrees, roughness x 0.8).

- ``usd: publish 10 MERL, fits cached, unchanged`` (target 3 s): ``usdbrdf publish`` of the
  stage after a first publish: collect (hashes from the recorded stat), validate, extract
  (recipes unchanged, nothing recomputed) and integrate (nothing re-authored). Baseline: the
  same publish into a fresh output folder, regenerating all 10 edited tables.
- ``usd: publish 10 MERL, fits cached, all edited`` (target 3 s): that cold publish itself
  (the stage as never published, a new output folder); ``extra`` splits it into
  collect/validate/extract/integrate. Its cost is the differential edit engine's: building an
  :class:`~brdf_usd.edit.EditSession` per table (two model evaluations over 1.46 M bins) dominates.
- ``usd: usdbrdf publish, fresh process, with previews`` (no target of its own): what a user
  waits for, ``usdbrdf publish --json`` in a new interpreter: start-up, imports, the first-use
  set-up (numba's, the MERL bin directions) and the previews hook,
  on top of the publish above; ``extra`` has the report's seconds.
- ``usd: republish 50 materials with previews, unchanged`` (target 1 s): ``publish`` of a
  50-material stage (10 edited, 40 unedited; fits cached) after a first publish with previews:
  the inputs match the latest version's manifest, so no version is made and no table is read.
  Baseline: the same publish plus what the publish before versions did on top of it with
  nothing changed: each edited table hashed to verify it (extract), and each table loaded and
  hashed for the preview's content address (the previews hook).
- ``usd: import brdf_usd`` (target 0.5 s): in a fresh interpreter (minus the interpreter's own
  start-up, timed alongside). Baseline: importing the USD layer eagerly
  (``brdf_usd.usd.publish`` with fit, edit, physics and pxr.Usd).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from . import Case, Result, median_time

PUBLISH_TARGET_S = 3.0
REPUBLISH_TARGET_S = 1.0
N_REPUBLISH = 50
N_REPUBLISH_EDITED = 10
IMPORT_TARGET_S = 0.5
N_MATERIALS = 10

_cache: dict = {}


def build_stage(folder: Path, n: int = N_MATERIALS, edited: int | None = None) -> Path:
    """The benchmark stage in ``folder`` (fits cached, the first ``edited`` materials edited,
    all of them by default)."""
    from dataclasses import replace

    import numpy as np

    from ..fit import fit
    from ..measured.merl import MerlBrdf
    from ..measured.synthetic import synthetic_merl
    from ..usd import author as A
    from ..usd import ops
    from ..usd.build import build_demo_asset
    from ..usd.stage import file_stat, open_stage, select_materials

    base, _ = synthetic_merl(seed=0, preset="gold")
    src = folder / "source"
    src.mkdir(parents=True)
    scales = [1.0 - 0.04 * k for k in range(n)]
    tables = {}
    for k, scale in enumerate(scales):
        raw = np.where(base.raw >= 0, base.raw * scale, base.raw)
        tables[f"mat{k:02d}"] = MerlBrdf(raw).save(src / f"mat{k:02d}.binary")
    stage_path = build_demo_asset(folder / "asset", tables)
    f0 = fit(base, "ggx", "log")
    stage = open_stage(stage_path)
    with A.editing(stage):
        for m, scale in zip(select_materials(stage, None), scales, strict=True):
            params = dict(f0.params)
            for name in ("diffuse", "specular"):
                params[name] = tuple(float(v) * scale for v in params[name])
            sha = m.sha256()
            A.write_measured_sha(m.prim, sha, file_stat(m.require_file()))
            A.write_fit(m.prim, replace(f0, params=params, measured_sha256=sha), sha)
    del stage
    for m in [f"/World/Looks/mat{k:02d}" for k in range(n if edited is None else edited)]:
        rough = f0.params["roughness"] * 0.8
        ops.edit_stage(stage_path, m, "ggx", sets={"roughness": float(f"{rough:.6g}")},
                       hue={"specular": 30.0})
    return stage_path


def _stage() -> Path:
    if "stage" not in _cache:
        folder = Path(tempfile.mkdtemp(prefix="usdbrdf-bench-"))
        _cache["folder"] = folder
        _cache["stage"] = build_stage(folder)
    return _cache["stage"]


def _publish(repeats: int) -> list[Result]:
    from ..usd.publish import publish

    stage = _stage()
    edits = stage.with_name(f"{stage.stem}.edits.usda")
    unpublished = edits.read_bytes()
    outs = []

    def cold():
        # as never published: the edits layer as it was, a new output folder
        edits.write_bytes(unpublished)
        out = _cache["folder"] / f"out{len(outs)}"
        outs.append(out)
        return publish(stage, out, with_previews=False)

    cold_reports = []
    times = []
    for _ in range(max(1, min(repeats, 3))):
        t0 = time.perf_counter()
        cold_reports.append(cold())
        times.append(time.perf_counter() - t0)
        if len(outs) > 1:  # keep the disk use at two output folders (~700 MB)
            shutil.rmtree(outs[-2], ignore_errors=True)
    cold_s = sorted(times)[len(times) // 2]
    last = outs[-1]
    warm_s = median_time(lambda: publish(stage, last, with_previews=False), repeats, warmup=1)
    again = publish(stage, last, with_previews=False)
    parts = cold_reports[-1].seconds
    # last: it links previews into the stage, which the publishes above leave out
    shutil.rmtree(last, ignore_errors=True)
    fresh_s, fresh_parts = _fresh_cli(stage, edits, unpublished, _cache["folder"] / "fresh", 2)
    shutil.rmtree(_cache.pop("folder"), ignore_errors=True)
    _cache.pop("stage", None)
    return [
        Result("usd: publish 10 MERL, fits cached, unchanged", warm_s, PUBLISH_TARGET_S,
               baseline_s=cold_s, repeats=repeats,
               note="republish with nothing changed; baseline regenerates all 10 tables",
               extra={"written": len(again.written)}),
        Result("usd: publish 10 MERL, fits cached, all edited", cold_s, PUBLISH_TARGET_S,
               repeats=len(times), note="cold publish: 10 edited tables regenerated",
               extra={f"{k}_ms": round(v * 1e3, 1) for k, v in parts.items()}),
        Result("usd: usdbrdf publish, fresh process, with previews", fresh_s, None,
               repeats=2, note="the CLI as a user runs it: interpreter, imports, first-use set-up"
               " (numba), 10 tables and 10 previews",
               extra={f"{k}_ms": round(v * 1e3, 1) for k, v in fresh_parts.items()}),
    ]


def _fresh_cli(stage: Path, edits: Path, unpublished: bytes, out: Path, repeats: int):
    """Median wall time of ``usdbrdf publish STAGE --out OUT --json`` in a new interpreter (the
    stage as never published each time) and the report's seconds of that run."""
    import json

    times, parts = [], {}
    for _ in range(repeats):
        edits.write_bytes(unpublished)
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", "from brdf_usd.cli import run; run()",
                            "publish", str(stage), "--out", str(out), "--json"],
                           capture_output=True, text=True, check=True)
        times.append(time.perf_counter() - t0)
        parts = json.loads(r.stdout)["seconds"]
    shutil.rmtree(out, ignore_errors=True)
    return sorted(times)[len(times) // 2], parts


def _import_time(code: str, repeats: int) -> float:
    times = []
    for _ in range(max(1, repeats)):
        r = subprocess.run([sys.executable, "-c", f"import time; t = time.perf_counter(); {code};"
                            " print(time.perf_counter() - t)"], capture_output=True, text=True,
                           check=True)
        times.append(float(r.stdout.strip()))
    return sorted(times)[len(times) // 2]


def _import(repeats: int) -> list[Result]:
    ours = _import_time("import brdf_usd", repeats)
    eager = _import_time("import brdf_usd.usd.publish, brdf_usd.fit, brdf_usd.edit, "
                         "brdf_usd.physics; from pxr import Usd", repeats)
    return [Result("usd: import brdf_usd", ours, IMPORT_TARGET_S, baseline_s=eager,
                   repeats=repeats, note="fresh interpreter; baseline imports eagerly")]


def _republish(repeats: int) -> list[Result]:
    from ..files import sha256_file
    from ..measured import load
    from ..render.context import egl_status
    from ..usd.publish import publish

    ok, why = egl_status()
    folder = Path(tempfile.mkdtemp(prefix="usdbrdf-bench-"))
    try:
        stage = build_stage(folder, N_REPUBLISH, N_REPUBLISH_EDITED)
        t0 = time.perf_counter()
        cold = publish(stage)
        cold_s = time.perf_counter() - t0
        reports = []
        warm_s = median_time(lambda: reports.append(publish(stage)), repeats, warmup=1)
        last = reports[-1]

        def before_versions():
            # what the publish before versions did on top, with nothing changed
            publish(stage)
            for m in last.materials:
                if m["edited"]:
                    sha256_file(m["file"])
                load(m["file"])
                sha256_file(m["file"])

        base_s = median_time(before_versions, max(1, min(repeats, 3)), warmup=0)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return [Result(
        f"usd: republish {N_REPUBLISH} materials with previews, unchanged", warm_s,
        REPUBLISH_TARGET_S, baseline_s=base_s, repeats=repeats,
        note=(f"{N_REPUBLISH_EDITED} edited, fits cached, previews cached; baseline adds the "
              "table reads of the publish before versions" + ("" if ok else
                                                               f"; NO previews: {why}")),
        extra={"new_version": last.new_version, "written": len(last.written),
               "cold_publish_s": round(cold_s, 2), "cold_previews": cold.previews_rendered,
               **{f"{k}_ms": round(v * 1e3, 1) for k, v in last.seconds.items()}})]


CASES = [Case("usd: publish", _publish), Case("usd: republish", _republish),
         Case("usd: import", _import)]
