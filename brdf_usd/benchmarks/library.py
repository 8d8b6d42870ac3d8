"""Benchmarks of the material library: building it on a process pool and on a Dask cluster, and
a nearest query.

- ``library: build N MERL, ggx, 2 workers`` (no target): :func:`brdf_usd.library.build.
  build_library` from scratch, GGX fits, a 2-process pool; baseline the same build on one
  worker (the ratio is the speed-up). ``extra``: seconds per material, the median fit seconds
  inside the workers (2 and 1), the largest worker's peak RSS and this process's. Each
  worker's first material also pays its start-up (imports, numba's cache, the bin
  directions). Tables are MERL materials rebuilt from their neural fits with the shared
  data's ``nbrdf_to_merl.py`` into a cache folder kept between runs
  (``$TMPDIR/usdbrdf-bench-library``); without the shared data, synthetic tables (noted).
  ``N``: ``USDBRDF_BENCH_LIBRARY_N`` (default 8; the full 100 take too long to rebuild each run).
- ``library: build N MERL, ggx, LocalCluster 2 workers`` (no target): the same build through a
  ``dask.distributed.LocalCluster`` (2 worker processes, one thread each; its start-up is not
  timed, it is in ``extra``).
- ``library: nearest query, 100 materials`` (target 1 ms): one query of
  :class:`brdf_usd.models.space.ParameterIndex` (cKDTree, built once) over 100 GGX parameter
  sets drawn in the parameters' bounds; baseline: the brute-force loop of
  :func:`brdf_usd.models.space.distance` over the 100.

Builds run ``min(repeats, 2)`` times each (they take seconds); the machine's load average is
recorded with each figure, since shared machines skew the speed-up.
"""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from . import Case, Result, median_time

QUERY_TARGET_S = 1e-3
N_DEFAULT = 8
_cache: dict = {}


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def tables() -> tuple[Path, str]:
    """(folder of N MERL tables, what they are), built once and cached between runs."""
    if "tables" in _cache:
        return _cache["tables"]
    from .method import shared_folder

    n = int(os.environ.get("USDBRDF_BENCH_LIBRARY_N", N_DEFAULT))
    shared = shared_folder()
    tool = shared / "tools" / "nbrdf_to_merl.py"
    root = Path(tempfile.gettempdir()) / "usdbrdf-bench-library"
    if tool.is_file() and (shared / "data" / "nbrdf" / "merl_nbrdf.npz").is_file():
        folder = root / f"merl-{n}"
        folder.mkdir(parents=True, exist_ok=True)
        names = subprocess.run([sys.executable, str(tool), "--list"], check=True,
                               capture_output=True, text=True).stdout.split()[:n]
        for name in names:
            out = folder / f"{name}.binary"
            if not out.is_file():
                subprocess.run([sys.executable, str(tool), name, str(out)], check=True,
                               stdout=subprocess.DEVNULL)
        what = f"{len(names)} MERL materials rebuilt from their neural fits"
    else:
        from ..measured.synthetic import synthetic_merl

        folder = root / f"synthetic-{n}"
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(n):
            out = folder / f"synthetic{i}.binary"
            if not out.is_file():
                synthetic_merl(seed=i, roughness=0.1 + 0.5 * i / max(1, n - 1))[0].save(out)
        what = f"{n} synthetic MERL tables (shared data absent)"
    _cache["tables"] = (folder, what)
    return folder, what


#: Per-material seconds inside the workers of the last build (worker start-up shows on the
#: first material of each worker).
_last: dict = {}


def _build(folder: Path, **how) -> float:
    from ..library.build import build_library

    out_dir = Path(tempfile.mkdtemp(prefix="usdbrdf-bench-lib-"))
    try:
        t0 = time.perf_counter()
        report = build_library([folder], out_dir / "library.usda", ["ggx"], bar=False, **how)
        _last["seconds"] = sorted(report.seconds.values())
        return time.perf_counter() - t0
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)


def _in_worker() -> float:
    import statistics

    return round(statistics.median(_last.get("seconds") or [0.0]), 3)


def _median(fn, repeats: int) -> float:
    import statistics

    return statistics.median(fn() for _ in range(max(1, min(repeats, 2))))


def _pool(repeats: int) -> list[Result]:
    folder, what = tables()
    n = len(list(folder.glob("*.binary")))
    one = _median(lambda: _build(folder, workers=1), repeats)
    one_fit = _in_worker()
    two = _median(lambda: _build(folder, workers=2), repeats)
    worker_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    self_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return [Result(f"library: build {n} MERL, ggx, 2 workers", two, baseline_s=one,
                   repeats=min(repeats, 2),
                   note=f"{what}; baseline 1 worker; {_load()}",
                   extra={"seconds_per_material": two / n, "materials": n,
                          "median_fit_s_in_worker": _in_worker(),
                          "median_fit_s_in_worker_1": one_fit,
                          "peak_worker_rss_mb": round(worker_mb, 1),
                          "peak_self_rss_mb": round(self_mb, 1)})]


def _dask(repeats: int) -> list[Result]:
    try:
        from distributed import LocalCluster
    except ImportError:
        return [Result("library: build on LocalCluster", 0.0,
                       note="skipped: pip install 'brdf_usd[cluster]'")]
    folder, what = tables()
    n = len(list(folder.glob("*.binary")))
    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=50) as cluster:
        start = time.perf_counter() - t0
        t = _median(lambda: _build(folder, dask=cluster.scheduler_address), repeats)
    return [Result(f"library: build {n} MERL, ggx, LocalCluster 2 workers", t,
                   repeats=min(repeats, 2), note=f"{what}; {_load()}",
                   extra={"seconds_per_material": t / n, "materials": n,
                          "median_fit_s_in_worker": _in_worker(),
                          "cluster_start_s": round(start, 2)})]


def _nearest(repeats: int) -> list[Result]:
    import numpy as np

    from ..models import MODELS
    from ..models.space import ParameterIndex, distance

    m = MODELS["ggx"]
    rng = np.random.default_rng(0)

    def draw():
        out = {}
        for spec in m.parameters:
            lo, hi = (float(b) for b in spec.bounds)
            lo = max(lo, 1e-3)
            if spec.kind == "colour":
                out[spec.name] = tuple(float(v) for v in rng.uniform(lo, hi, 3))
            else:
                out[spec.name] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        return out

    sets = [(f"m{i}", draw()) for i in range(100)]
    ParameterIndex(m, sets[:2])  # first use: the index's set-up
    t0 = time.perf_counter()
    index = ParameterIndex(m, sets)
    build = time.perf_counter() - t0
    query = {"roughness": 0.2, "specular": (0.9, 0.6, 0.2)}
    full = index.complete(query)
    ours = median_time(lambda: index.query(query, k=2), max(repeats, 50) * 10)
    naive = median_time(lambda: sorted((distance(m, full, p), n) for n, p in sets)[:2],
                        max(repeats, 5))
    assert [n for n, _ in index.query(query, k=2)] == \
        [n for _, n in sorted((distance(m, full, p), n) for n, p in sets)[:2]]
    return [Result("library: nearest query, 100 materials", ours, target_s=QUERY_TARGET_S,
                   baseline_s=naive, repeats=max(repeats, 50) * 10,
                   note=f"cKDTree built once ({build * 1e3:.2f} ms); baseline brute-force "
                        f"distance(); {_load()}")]


CASES = [Case("library: build", _pool), Case("library: build on Dask", _dask),
         Case("library: nearest", _nearest)]
