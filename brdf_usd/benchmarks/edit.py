"""Benchmarks of the differential edit on a full MERL table (1,458,000 bins x 3).

The table is built synthetically (``MerlBrdf.from_values`` of a GGX evaluation with 5% noise and
unmeasured bins below the horizon), so the cases run anywhere. Each figure is a median; the
naive baseline is timed in the same run: evaluate the model twice at every sample direction with
numpy, apply the transfer elementwise (``brdf_usd.edit.transfer.transfer``, the default ``auto``)
and build the table with ``replace``. Every edit uses the defaults a user gets (transfer auto,
the fit's log error given as a fit from ``brdf_usd.fit`` carries it).

Figures (``Result.extra`` holds the parts):

- ``edit: full MERL edit`` (roughness and colours changed; target 30 ms): ``EditSession.apply``,
  which returns a new :class:`MerlBrdf`, each run a new edit (its energy factors found, not
  recalled from the last run). ``coefficients_ms`` is the edit's own pass
  (``EditSession.coefficients``), ``replace_ms`` the format's ``replace`` (a ``np.where`` over the
  raw table) that any edit pays to build the result.
- ``edit: colour-only MERL edit`` (target 5 ms): the same, editing colours only
  (``c + s sum_k basis_k dx_k``, no model evaluation).
- ``... (one core)`` the same with ``parallel=False``.
- ``edit: auto-blend full MERL edit``: ``blend="auto"`` (one extra read-only pass for the
  share of the residual the transfer changes).
- ``edit: one-shot brdf_usd.edit (full)``: the front function, which builds its EditSession lazily
  (rho(p_fit) and the GGX geometry, not the basis) for one edit, against the same baseline.
- ``edit: Editor construction``: evaluates rho(p_fit) and the linear basis once (not part of
  the per-edit figures). ``memcpy_ms`` in every result is one copy of the raw table
  (35 MB) into a kept buffer, the machine's memory floor at the time of the run: the colour-only
  pass writes into a kept buffer too, and only where measured, so it can beat it.
"""

from __future__ import annotations

import time

import numpy as np

from . import Case, Result, median_time

FULL_TARGET_S = 0.030
COLOUR_TARGET_S = 0.005

FIT = {"diffuse": (0.1, 0.05, 0.03), "specular": (0.85, 0.6, 0.32), "roughness": 0.32}
FULL_EDIT = {"roughness": 0.2, "specular": (0.3, 0.6, 0.9)}
COLOUR_EDIT = {"diffuse": (0.05, 0.08, 0.12), "specular": (0.3, 0.6, 0.9)}

_cache: dict = {}


def table():
    """The synthetic MERL table (built once per process)."""
    if "table" not in _cache:
        from ..measured.merl import N_BINS, MerlBrdf
        from ..models import MODELS

        m0 = MerlBrdf(np.zeros((3, N_BINS)))
        wi, wo = m0.directions
        truth = {"diffuse": (0.1, 0.05, 0.03), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}
        rng = np.random.default_rng(0)
        rho = MODELS["ggx"].evaluate(truth, wi, wo) * (1 + 0.05 * rng.standard_normal((N_BINS, 3)))
        valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        _cache["table"] = MerlBrdf.from_values(np.clip(rho, 0.0, None), valid)
    return _cache["table"]


def fit_error() -> float:
    """The log-metric error of FIT on the table (what a fit from ``brdf_usd.fit`` carries)."""
    if "fit_error" not in _cache:
        from ..fit import fit_errors

        _cache["fit_error"] = fit_errors(table(), "ggx", FIT)["log"]
    return _cache["fit_error"]


def naive_edit(measured, model, fit_params, params):
    """The baseline: two numpy evaluations and the formula, then ``replace``."""
    wi, wo = measured.directions
    from ..edit.transfer import DEFAULT_TRANSFER, TAU, eps_for, transfer

    p = model.check(params, base=fit_params)
    s = measured.factors
    c = measured.coefficients
    e = s * model.evaluate(p, wi, wo)
    f = s * model.evaluate(fit_params, wi, wo)
    t = transfer(DEFAULT_TRANSFER, c, f, e, s * eps_for(model, fit_params), TAU)
    return measured.replace(np.where(measured.valid, t, c))


def _memcpy_ms(m) -> float:
    """One copy of the raw table into a kept buffer (``np.copyto``, a memcpy), in ms."""
    raw = np.asarray(m.coefficients).T
    out = np.empty_like(raw)
    return round(median_time(lambda: np.copyto(out, raw), 9, warmup=1) * 1e3, 3)


def _edit_results(repeats: int, params: dict, label: str, target: float) -> list[Result]:
    from ..edit import EditSession
    from ..models import MODELS

    m = table()
    model = MODELS["ggx"]
    base = median_time(lambda: naive_edit(m, model, FIT, params), max(3, repeats // 4))
    results = []
    for parallel, suffix in ((True, ""), (False, " (one core)")):
        ed = EditSession(m, model, FIT, parallel=parallel, fit_error=fit_error())

        def fresh(run, ed=ed):  # a new edit: its energy factors are found too, not recalled
            ed._last_q = None
            return run(params)

        t = median_time(lambda: fresh(ed.apply), repeats, warmup=2)  # noqa: B023
        coeffs = median_time(lambda: fresh(ed.coefficients), repeats)  # noqa: B023
        c = ed.coefficients(params)
        rep = median_time(lambda: m.replace(c), repeats)  # noqa: B023
        mc = _memcpy_ms(m)
        results.append(Result(
            f"edit: {label} MERL edit{suffix}", t, target, base, repeats,
            note=f"EditSession.apply: edit pass {coeffs * 1e3:.3g} ms + MerlBrdf.replace "
                 f"{rep * 1e3:.3g} ms; one 35 MB memcpy {mc:.3g} ms",
            extra={"coefficients_ms": round(coeffs * 1e3, 3), "replace_ms": round(rep * 1e3, 3),
                   "memcpy_ms": mc},
        ))
    return results


def run_full(repeats: int) -> list[Result]:
    return _edit_results(repeats, FULL_EDIT, "full", FULL_TARGET_S)


def run_colour(repeats: int) -> list[Result]:
    return _edit_results(repeats, COLOUR_EDIT, "colour-only", COLOUR_TARGET_S)


def run_auto(repeats: int) -> list[Result]:
    from ..edit import EditSession

    m = table()
    ed = EditSession(m, "ggx", FIT, fit_error=fit_error())
    params = {"roughness": 0.05}

    def once():
        ed._last_fraction = None  # the editor remembers the last fraction; time the pass too
        ed.apply(params, "auto")

    t = median_time(once, repeats, warmup=2)
    f = ed.clamped_fraction(params)
    return [Result("edit: auto-blend full MERL edit", t, None, None, repeats,
                   note="blend='auto': lost-fraction pass + edit pass",
                   extra={"clamped_fraction": round(f, 4), "memcpy_ms": _memcpy_ms(m)})]


def run_oneshot(repeats: int) -> list[Result]:
    from ..edit import edit
    from ..fit import Fit
    from ..models import MODELS

    m = table()
    fit = Fit("ggx", "log", dict(FIT), {"log": fit_error()}, 0, 0.0)
    n = max(3, repeats // 4)
    base = median_time(lambda: naive_edit(m, MODELS["ggx"], FIT, FULL_EDIT), n)
    t = median_time(lambda: edit(m, fit, FULL_EDIT), n)
    return [Result("edit: one-shot brdf_usd.edit (full)", t, None, base, n,
                   note="edit(measured, fit, params): builds an EditSession lazily, one edit")]


def run_construct(repeats: int) -> list[Result]:
    from ..edit import EditSession

    m = table()
    _ = m.directions, m.weights  # cached per process by the MERL format, not part of it
    n = max(1, min(3, repeats))
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        EditSession(m, "ggx", FIT, fit_error=fit_error())
        times.append(time.perf_counter() - t0)
    times.sort()
    return [Result("edit: Editor construction", times[len(times) // 2], None, None, n,
                   note="evaluates rho(p_fit), the linear basis and the kernel geometry once")]


CASES = [
    Case("edit-full", run_full),
    Case("edit-colour", run_colour),
    Case("edit-auto", run_auto),
    Case("edit-oneshot", run_oneshot),
    Case("edit-construct", run_construct),
]
