"""Benchmarks of fitting a full MERL table (1,458,000 bins x 3).

The table is measured-like and synthetic (:func:`brdf_usd.measured.synthetic.synthetic_merl`,
preset ``red_plastic``: GGX base lobe, Burley diffuse, a clear coat, noise and holes), so the
cases run anywhere and no model fits it exactly. Each figure is the median wall time of
``brdf_usd.fit.fit(table, model, metric)``. The table's sample directions and weights are a
property of the MERL sampling, computed once per process (~1 s) and shared by every table, so
they are computed before timing and not counted (``directions_s`` in ``extra`` gives their
cost). Everything else — the pass over the table, the subsampling, the solver and the errors on
every sample inside the cut-off — is counted.

The naive baseline, timed in the same process: :func:`scipy.optimize.least_squares` over all the
model's parameters at once, on every valid bin inside the cut-off, with its default
finite-difference Jacobian, from the model's defaults, one start and ``BASELINE_NFEV``
evaluations (so it is a lower bound on what a naive fit costs; its error is reported too).

One-core figure: the fit's own kernels are single-threaded; run with ``OPENBLAS_NUM_THREADS=1``
(and ``OMP_NUM_THREADS=1``) so numpy's BLAS (the least-squares SVD) stays on one core as well.
``cpu_ms`` in ``extra`` is the median process CPU time per fit: on one core and a shared, loaded
machine it is the figure that the other processes do not inflate.
"""

from __future__ import annotations

import time

import numpy as np

from . import Case, Result, median_time

TARGETS = {"ggx": 0.5, "ashikhmin_shirley": 2.0, "abc": 2.0}
BASELINE_NFEV = 4

_cache: dict = {}


def table():
    """The synthetic measured-like MERL table (built once per process)."""
    if "table" not in _cache:
        from ..measured.merl import bin_directions
        from ..measured.synthetic import synthetic_merl

        t0 = time.perf_counter()
        bin_directions()
        _cache["directions_s"] = time.perf_counter() - t0
        _cache["table"] = synthetic_merl(seed=0, preset="red_plastic")[0]
    return _cache["table"]


def naive_fit(measured, model_name: str, metric: str, max_nfev: int = BASELINE_NFEV):
    """Plain least squares over every parameter and every valid bin, finite differences."""
    from importlib import import_module

    from scipy.optimize import least_squares

    from ..models import MODELS

    fitmod = import_module("brdf_usd.fit.metrics")
    problem = import_module("brdf_usd.fit.problem")

    model = MODELS[model_name]
    d = problem._prepare(measured, 80.0)
    wi, wo = d.directions
    names = [(p.name, p.size, p.bounds) for p in model.parameters]
    x0 = np.concatenate([np.ravel(np.broadcast_to(model.check({})[n], (s,))) for n, s, _ in names])
    lo = np.concatenate([[b[0]] * s for _, s, b in names])
    hi = np.concatenate([[b[1]] * s for _, s, b in names])
    sw = np.sqrt(d.w)

    def unpack(x):
        out, i = {}, 0
        for n, s, _ in names:
            out[n] = tuple(x[i:i + s]) if s == 3 else float(x[i])
            i += s
        return out

    def fun(x):
        rho = model.evaluate(unpack(np.clip(x, lo, hi)), wi, wo)
        return (sw * fitmod._residuals(metric, rho, d)).ravel()

    res = least_squares(fun, np.clip(x0, lo, hi), bounds=(lo, hi), max_nfev=max_nfev)
    return unpack(np.clip(res.x, lo, hi))


def _median_cpu(fn, repeats: int) -> float:
    """Median CPU time of the process per call (robust on a shared, loaded machine)."""
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return float(np.median(times))


def _run(model: str, repeats: int) -> list[Result]:
    from ..fit import fit

    m = table()
    results = []
    for metric in ("log", "l2"):
        f = fit(m, model, metric)  # warm-up: numba's cached kernels load on the first call
        t = median_time(lambda: fit(m, model, metric), repeats, warmup=0)  # noqa: B023
        cpu = _median_cpu(lambda: fit(m, model, metric), repeats)  # noqa: B023
        t0 = time.perf_counter()
        naive = naive_fit(m, model, metric)
        base = time.perf_counter() - t0
        from ..fit import fit_errors

        results.append(Result(
            f"fit: {model} {metric} full MERL", t, TARGETS[model], base, repeats,
            note=f"fit() vs naive least_squares (all bins, FD Jacobian, 1 start, "
                 f"{BASELINE_NFEV} evaluations, timed once)",
            extra={"cpu_ms": round(cpu * 1e3, 1), "samples": f.samples,
                   "error": round(f.errors[metric], 6),
                   "baseline_error": round(fit_errors(m, model, naive)[metric], 6),
                   "directions_s": round(_cache.get("directions_s", 0.0), 3)},
        ))
    return results


CASES = [
    Case("fit-ggx", lambda repeats: _run("ggx", repeats)),
    Case("fit-ashikhmin-shirley", lambda repeats: _run("ashikhmin_shirley", repeats)),
    Case("fit-abc", lambda repeats: _run("abc", repeats)),
]
