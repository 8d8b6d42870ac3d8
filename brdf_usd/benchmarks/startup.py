"""What a one-shot user gets: fresh processes, first calls and an empty kernel cache.

A pipeline runs ``usdbrdf`` as one-shot processes (a publish hook per asset, a render-farm job
per material, a fresh container per job), so the warm in-process figures of the other areas
are not what it waits for. Every figure here is a ratio of two things measured in the same run
(the machine is shared and noisy); the table is a synthetic, measured-like MERL table
(:func:`brdf_usd.measured.synthetic.synthetic_merl`, preset ``gold``) in a temporary folder.

- ``first use, empty kernel cache``: ``usdbrdf edit T --set roughness=0.3 -o OUT`` (and
  ``usdbrdf fit T``) with ``NUMBA_CACHE_DIR`` an empty folder (a new user, a new container),
  against the same command once that cache is filled; and the seconds that run spent
  compiling, from numba's compile events (the goal: at most 3 s). ``extra_cpu_s`` in ``extra``
  is the CPU time the first run spent beyond the second: compiling, caching the kernels, and
  computing the constant arrays of :mod:`brdf_usd._array_cache` the first time.
- ``first call in a fresh process``: fit, edit, verdict and a preview, each called twice in one
  new interpreter (the cache as a user has it after first use); the ratio is first / second.
- ``usdbrdf fit FILE``: the whole command's wall time against the in-process fit's.
- ``import brdf_usd`` and ``usdbrdf --help`` against ``python -c pass``.
- ``publish, fresh process``: ``usdbrdf publish --json`` of 10 edited materials with previews
  in a new interpreter (from :mod:`brdf_usd.benchmarks.usd`).

Not part of the default run (``usdbrdf bench --area startup``, about a minute or two on 2
cores: the empty-cache runs compile every kernel an edit needs).
"""

from __future__ import annotations

import atexit
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from . import Case, Result

#: Goals of the one-shot figures (seconds; ratios where named so).
COMPILE_GOAL_S = 3.0
FIRST_CALL_GOAL = 1.5
FIT_CLI_GOAL_S = 0.8
HELP_GOAL_S = 0.3
PUBLISH_GOAL_S = 5.0

_cache: dict = {}


def _folder() -> Path:
    if "folder" not in _cache:
        from ..measured.synthetic import synthetic_merl

        folder = Path(tempfile.mkdtemp(prefix="usdbrdf-startup-"))
        atexit.register(shutil.rmtree, folder, True)  # also where the first-use case never runs
        synthetic_merl(seed=0, preset="gold")[0].save(folder / "gold.binary")
        _cache["folder"] = folder
    return _cache["folder"]


def _run(args: list[str], env: dict | None = None) -> tuple[float, float, str]:
    """(wall s, CPU s of the child, stdout) of a new interpreter running ``args``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, *args], capture_output=True, text=True,
                       env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode not in (0, 1):  # 1: a verdict, not a failure
        raise RuntimeError(f"{' '.join(args)} failed ({r.returncode}): {r.stderr.strip()}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, r.stdout


def _cli(*args: str) -> list[str]:
    return ["-c", "from brdf_usd.cli import run; run()", *args]


def _median(values):
    v = sorted(values)
    return v[len(v) // 2]


#: The CLI, with numba's compile events summed (outermost ones only: a kernel's compile
#: includes its callees') and written as JSON to the file named by the first argument.
_TIMED_CLI = r"""
import atexit, json, sys, time
from brdf_usd._imports import when_imported
report, sys.argv = sys.argv[1], ["usdbrdf", *sys.argv[2:]]
spent = {"compile_s": 0.0, "kernels": 0}
def listen():
    from numba.core import event
    class Compiles(event.Listener):
        depth = 0
        def on_start(self, ev):
            if self.depth == 0:
                self.t0 = time.perf_counter()
            self.depth += 1
        def on_end(self, ev):
            self.depth -= 1
            if self.depth == 0:
                spent["compile_s"] += time.perf_counter() - self.t0
                spent["kernels"] += 1
    event.register("numba:compile", Compiles())
when_imported("numba", listen)
atexit.register(lambda: open(report, "w").write(json.dumps(spent)))
from brdf_usd.cli import run
run()
"""


def _first_use(repeats: int) -> list[Result]:
    folder = _folder()
    table = str(folder / "gold.binary")
    commands = {
        "edit": ("edit", table, "--set", "roughness=0.3", "-o", str(folder / "out.binary")),
        "fit": ("fit", table, "--json"),
    }
    report = folder / "compiles.json"
    out = []
    for name, args in commands.items():
        cold, warm, compiles = [], [], []
        for k in range(max(1, min(repeats, 2))):
            env = {"NUMBA_CACHE_DIR": str(folder / f"numba-{name}-{k}")}
            report.unlink(missing_ok=True)
            cold.append(_run(["-c", _TIMED_CLI, str(report), *args], env))
            compiles.append(json.loads(report.read_text()))
            warm.append(_run(_cli(*args), env))
        cw, cc = _median([c[0] for c in cold]), _median([c[1] for c in cold])
        ww, wc = _median([w[0] for w in warm]), _median([w[1] for w in warm])
        spent = _median([c["compile_s"] for c in compiles])
        extra = {"first_cpu_s": round(cc, 2), "warm_cpu_s": round(wc, 2),
                 "extra_cpu_s": round(cc - wc, 2), "kernels_compiled": compiles[0]["kernels"]}
        out.append(Result(
            f"startup: usdbrdf {name}, first use (empty kernel cache)", cw, None,
            baseline_s=ww, repeats=len(cold),
            note="vs the same command with the cache filled (the difference: compiling, and "
                 "computing the constant arrays of the array cache once)", extra=extra))
        out.append(Result(
            f"startup: usdbrdf {name}, first use: seconds compiling", spent, COMPILE_GOAL_S,
            repeats=len(cold), note="numba's compile events of that run, outermost ones "
                                    f"summed; target {COMPILE_GOAL_S:g} s", extra=extra))
    return out


#: The first and second call of each operation in one fresh interpreter, printed as JSON.
_CALLS = r"""
import json, sys, time
import brdf_usd
from brdf_usd.physics import verdict
m = brdf_usd.load(sys.argv[1])
out = {}
def twice(name, fn):
    t = []
    for _ in range(2):
        t0 = time.perf_counter(); r = fn(); t.append(time.perf_counter() - t0)
    out[name] = t
    return r
f = twice("fit", lambda: brdf_usd.fit(m, "ggx", "log"))
e = twice("edit", lambda: brdf_usd.edit(m, f, {"roughness": 0.3}))
twice("verdict", lambda: verdict(e, m))
if len(sys.argv) > 2:
    from brdf_usd.render.previews import Renderer, Shading, default_scene
    r = Renderer(128, scene=default_scene())
    s = Shading("edited", "ggx", f.params, {**f.params, "roughness": 0.3}, 0.0, m)
    twice("preview", lambda: r.render(s))
    r.release()
print(json.dumps(out))
"""


def _first_calls(repeats: int) -> list[Result]:
    from ..render.context import egl_status

    folder = _folder()
    table = str(folder / "gold.binary")
    args = ["-c", _CALLS, table] + (["preview"] if egl_status()[0] else [])
    _run(args)  # fill the kernel cache where the user's cache is
    runs = [json.loads(_run(args)[2]) for _ in range(max(1, min(repeats, 3)))]
    out = []
    for name in runs[0]:
        first = _median([r[name][0] for r in runs])
        second = _median([r[name][1] for r in runs])
        out.append(Result(f"startup: first call of {name} in a fresh process", first,
                          FIRST_CALL_GOAL * second, baseline_s=second, repeats=len(runs),
                          note=f"vs the second call; target {FIRST_CALL_GOAL:g}x of it"))
    fit_cli = _median([_run(_cli("fit", table, "--json"))[0] for _ in range(max(1, repeats))])
    out.append(Result("startup: usdbrdf fit FILE (whole command)", fit_cli, FIT_CLI_GOAL_S,
                      baseline_s=_median([r["fit"][1] for r in runs]), repeats=repeats,
                      note="vs the in-process fit (its second call)"))
    return out


def _interpreter(repeats: int) -> list[Result]:
    n = max(3, repeats)
    bare = _median([_run(["-c", "pass"])[0] for _ in range(n)])
    imp = _median([_run(["-c", "import brdf_usd"])[0] for _ in range(n)])
    helps = _median([_run(_cli("--help"))[0] for _ in range(n)])
    return [
        Result("startup: python -c 'import brdf_usd'", imp, None, baseline_s=bare, repeats=n,
               note="vs python -c pass"),
        Result("startup: usdbrdf --help", helps, HELP_GOAL_S, baseline_s=bare, repeats=n,
               note="vs python -c pass"),
    ]


def _publish(repeats: int) -> list[Result]:
    from .usd import _fresh_cli, build_stage

    folder = Path(tempfile.mkdtemp(prefix="usdbrdf-startup-publish-"))
    try:
        stage = build_stage(folder)
        edits = stage.with_name(f"{stage.stem}.edits.usda")
        fresh_s, parts = _fresh_cli(stage, edits, edits.read_bytes(), folder / "out",
                                    max(1, min(repeats, 2)))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return [Result("startup: usdbrdf publish, 10 edited with previews, fresh process", fresh_s,
                   PUBLISH_GOAL_S, repeats=max(1, min(repeats, 2)),
                   note="interpreter, imports, kernels, 10 tables and 10 studio previews",
                   extra={f"{k}_ms": round(v * 1e3, 1) for k, v in parts.items()})]


def _cleanup(results: list[Result]) -> list[Result]:
    folder = _cache.pop("folder", None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)
    return results


CASES = [
    Case("startup: interpreter", _interpreter),
    Case("startup: first calls", _first_calls),
    Case("startup: first use", lambda n: _cleanup(_first_use(n))),
    Case("startup: publish", _publish),
]
