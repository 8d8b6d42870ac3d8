"""Fit analytic BRDF models to measured BRDFs: the metrics and the solver.

Metrics
-------
Both metrics run over the samples k that are measured (``valid``; unmeasured samples, NaN in
``samples``, are left out), have a positive solid-angle weight ``w_k = measured.weights[k]``
(sr^2, the format's quadrature weight) and lie inside the grazing cut-off (theta_i <= cutoff and
theta_o <= cutoff, default 80 degrees, as Ngan et al. 2005 and Löw et al. 2012 do). Measured
values are clamped at 0 (some files hold small negative noise). With ``rho_f`` the model and
``rho_m`` the measurement, per channel c, summing over the samples where c is measured:

``"l2"`` (cosine-weighted L2)::

    E_c^2 = sum_k w_k cos_i cos_o (rho_f - rho_m)^2 / sum_k w_k

(weighting by cos_i cos_o rather than cos_i alone keeps the metric reciprocal.)

``"log"`` (the E2 metric of Löw, Kronander, Ynnerman and Unger, "BRDF models for accurate and
efficient rendering of glossy surfaces", ACM TOG 31(1), 2012: the log of one plus the BRDF times
cos theta_i, each sample weighted by the solid angle W_p it stands for)::

    E_c^2 = sum_k w_k (ln(1 + cos_i rho_f) - ln(1 + cos_i rho_m))^2 / sum_k w_k

The reported error averages the channels' squared errors before the root,
``E = sqrt((E_r^2 + E_g^2 + E_b^2) / 3)``, which is exactly what the least-squares solver
minimises.

Solver
------
1. **Subsampling that keeps the peak.** Samples are stratified over theta_h (computed from the
   sample directions, so any format works) in :data:`N_STRATA` strata uniform in
   sqrt(theta_h); every sample with theta_h below :data:`PEAK_DEG` is kept, the other strata
   are Poisson-sampled with a quota mixing an equal share per stratum and a share by solid-angle
   mass. Kept samples are weighted by the inverse of their inclusion probability
   (Horvitz-Thompson), so the subsampled metric sums are unbiased estimates of the full ones.
2. **Variable projection.** For given scalar parameters (roughness; exponent; B, C, ior) the model
   is linear in its colours: ``rho_c = sum_k basis_k x[k, c] + offset_c``
   (``Model.linear_basis``), so under a weighted L2 objective the colours are solved exactly, per
   channel, as a box-bounded least-squares problem (:func:`_box_lsq`). The "l2" metric is such an
   objective; for "log" the projection uses the weights of its first-order expansion around the
   measurement, ``w cos_i^2 / (1 + cos_i rho_m)^2``.
3. **Multi-start.** On a coarse subsample (:data:`COARSE_SAMPLES`), the projected objective is
   evaluated on a grid of the scalar (one scalar) or a scrambled Sobol design plus the defaults
   (several), in each parameter's own space (log for roughness-like ones). Under "log" each
   start is scored by the log metric itself, after one Gauss-Newton step of the colours from the
   projected solution. The best distinct starts (for one scalar, the grid's local minima) are
   refined on the coarse level (step 4), and the winner is refined again on the full subsample.
4. **Joint refinement.** Every parameter (colours and scalars, scalars in their own space) is
   refined by SciPy's Trust Region Reflective least squares (:mod:`._trf`: the code path of
   :func:`scipy.optimize.least_squares` that the fit uses, without importing scipy.optimize)
   under the chosen metric, with bounds and an analytic Jacobian: through the linear
   structure for the colours and through analytic derivatives of the basis for the scalars
   (:mod:`brdf_usd.fit._kernels` for GGX, Ashikhmin-Shirley and ABC; a model without a
   kernel falls back to central differences of its basis, the only finite differences used).
   It stops at a relative cost change of 1e-6: on the large residuals of the log metric
   Gauss-Newton converges linearly, and the last digits do not change the error.
   :func:`thorough_fit` is the slow reference: every sample, every start refined, tight
   tolerances.

5. **Plausible, and the measurement's energy.** The fitted model is energy-conserving at every
   incident angle and close to the measurement's hemispherical albedo (:mod:`.energy`; below).

The reported errors are computed on every sample inside the cut-off, not on the subsample;
``Fit.samples`` is the number of samples the solver used.

The model as fitted
-------------------
The model formulas are those of :mod:`brdf_usd.models` (unchanged: the kernels, the GLSL
previews and the reference vectors evaluate the same functions); the fit restricts their
parameters. With ``a_c(theta_i)`` the model's directional albedo (:func:`brdf_usd.physics.
model_albedo`) and ``H_c`` a hemispherical albedo (:func:`brdf_usd.physics.hemispherical_albedo`,
the directional albedo averaged with weight ``cos_i / pi``), per channel c:

- **plausible**: ``a_c(theta) <= 1`` at every theta of :data:`brdf_usd.physics.DENSE_THETA_I`
  (0 to 85 degrees by 1, the range the plausibility verdict judges). This bounds the colours
  together: for GGX + Lambert, ``diffuse + F0 E_1(theta) + E_0(theta) <= 1`` with ``E_1, E_0``
  the albedos of the specular lobe's F0 part and of its Schlick part ``(1 - wi.h)^5`` (the
  diffuse term takes only what the lobe leaves, at the angle where the lobe reflects most);
  for Ashikhmin-Shirley ``Rd (1 - Rs) D(theta) + Rs S_1(theta) + S_0(theta) <= 1`` (and
  ``Rd <= 1``); for ABC ``kD + A S(theta) <= 1``. Beyond 85 degrees a bright glossy dielectric's
  Lambert + Schlick-GGX fit can exceed 1 (alumina-oxide: 1.13 at 89 degrees), because Lambert's
  term is not weighted by what the lobe leaves at each angle: holding 0 to 89 degrees costs
  that fit 73% more error (diffuse 0.31 -> 0.19), where holding 0 to 85 costs 3%.
- **energy**: ``|H_fit / H_measured - 1| <= 0.05`` (:data:`.energy.ENERGY_TOLERANCE`) where that
  costs at most 8% more error in the channel (:data:`.energy.ENERGY_ERROR`); otherwise the
  fit's energy moves toward the measurement's as far as that 8% allows. Schlick's Fresnel
  reaches 1 at grazing whatever F0 is, so a GGX or Ashikhmin-Shirley lobe has an energy floor
  (0.048 for a smooth lobe with F0 = 0): a measurement whose albedo does not rise at grazing
  (ilm_solo_m_68, specular-black-phenolic) cannot be matched without losing its lobe, and keeps
  its lobe.

The constraints are linear in the colours at given scalar parameters, so the colours are solved
exactly as a small quadratic program (:func:`.energy.constrained_lsq`); the scalars feel the
plausibility through penalty residuals of the refinement (step 4), and the final colours are
solved on the physics module's own quadrature and checked on the dense grid. A measurement that
itself reflects more than it receives (directional albedo above 1.01) gets one warning (logged;
one line on stderr from the CLI) and the closest plausible fit.

Layout
------
:mod:`.problem` (the samples and a model's unknowns, which every other module reads),
:mod:`.metrics` (the metrics), :mod:`.sampling` (step 1), :mod:`.solver` (steps 2-4),
:mod:`.energy` (step 5), :mod:`._kernels` (numpy), :mod:`._trf` (the least-squares solver),
:mod:`.result` (:class:`Fit`). The fit loads neither numba nor scipy.optimize (a one-shot
``usdbrdf fit`` of a MERL table would spend most of its time importing them). This front
holds :func:`fit`, :func:`thorough_fit` and :func:`error_table` and re-exports the public names,
loading them on first use.

``brdf_usd.fit`` is the function :func:`fit`, whether or not this package was imported (see
:mod:`brdf_usd.edit`: the same holds for ``brdf_usd.edit``). Reach the package with ``from
brdf_usd.fit import ...`` (``from brdf_usd.fit import metrics``) or
``importlib.import_module("brdf_usd.fit.metrics")``, not ``import brdf_usd.fit.metrics as m``.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from .._lazy import lazy_exports

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from ..measured.base import MeasuredBrdf
    from .metrics import METRICS, PEAK_DEG, fit_errors
    from .result import Fit
    from .sampling import N_STRATA, TARGET_SAMPLES
    from .solver import COARSE_SAMPLES, TR_SOLVER

#: Public name -> the submodule that defines it (loaded on first use: ``import brdf_usd`` loads
#: this front, which must not load numpy).
_EXPORTS = {
    "COARSE_SAMPLES": "solver",
    "Fit": "result",
    "METRICS": "metrics",
    "N_STRATA": "sampling",
    "PEAK_DEG": "metrics",
    "TARGET_SAMPLES": "sampling",
    "TR_SOLVER": "solver",
    "fit_errors": "metrics",
}


def fit(
    measured: MeasuredBrdf,
    model: str = "ggx",
    metric: str = "log",
    *,
    cutoff_deg: float = 80.0,
    seed: int = 0,
) -> Fit:
    """Fit an analytic model to a measured BRDF.

    Parameters
    ----------
    measured : the measured BRDF (any format of :mod:`brdf_usd.measured`).
    model : model name, a key of ``brdf_usd.MODELS`` (``"ggx"``, ``"ashikhmin_shirley"``,
        ``"abc"``); an unknown name raises :class:`~brdf_usd.errors.UnknownModelError`.
    metric : ``"log"`` (Löw et al. 2012 E2) or ``"l2"`` (cosine-weighted); see the module
        docstring. Anything else raises :class:`~brdf_usd.errors.ParameterValueError`.
    cutoff_deg : grazing cut-off in degrees (samples with theta_i or theta_o above it are left
        out of the fit and of the errors).
    seed : seed of the subsampling and of the multi-start design (fits are deterministic).

    Returns
    -------
    :class:`Fit` with the parameters, the errors under every metric (on all samples inside the
    cut-off), the number of samples the solver used and the wall time. ``measured_sha256`` is
    left ``None``; callers that know the file's hash set it with :func:`dataclasses.replace`.
    """
    from .solver import _one_blas_thread, _run

    with _one_blas_thread():
        result = _run(measured, model, metric, cutoff_deg, seed)
    log.info("fitted %s (%s metric) to %s in %.2f s: error %.5g on %d samples", model, metric,
             getattr(measured, "path", None) or "a BRDF in memory", result.seconds,
             result.errors.get(metric, float("nan")), result.samples)
    return result


def thorough_fit(
    measured: MeasuredBrdf, model: str = "ggx", metric: str = "log", *,
    cutoff_deg: float = 80.0, seed: int = 0, n_starts: int = 32, target: int = 0,
) -> Fit:
    """A slow reference search: every sample (``target=0``; else that many), a long refinement
    from *every* start (no ranking), to check that :func:`fit` finds the optimum."""
    from .solver import _one_blas_thread, _run

    with _one_blas_thread():
        return _run(measured, model, metric, cutoff_deg, seed, target=target,
                    n_starts=n_starts, polish=10**9, max_nfev=200, coarse=0, tol=1e-10)


def error_table(paths, models=("ggx", "ashikhmin_shirley", "abc")) -> str:
    """A markdown table of fit errors: per material and model, the log error of the log fit and
    the L2 error of the L2 fit (``python -m brdf_usd.fit --table FILE...`` prints it)."""
    from pathlib import Path

    from ..measured import load

    head = "| material | " + " | ".join(f"{m} log | {m} L2" for m in models) + " |"
    rule = "|---|" + "---:|---:|" * len(models)
    rows = [head, rule]
    for path in paths:
        measured = load(path)
        cells = []
        for m in models:
            cells.append(f"{fit(measured, m, 'log').errors['log']:.4f}")
            cells.append(f"{fit(measured, m, 'l2').errors['l2']:.4f}")
        name = Path(path).name.split(".")[0].removesuffix("_rgb")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)


__all__ = [
    "COARSE_SAMPLES",
    "METRICS",
    "N_STRATA",
    "PEAK_DEG",
    "TARGET_SAMPLES",
    "TR_SOLVER",
    "Fit",
    "error_table",
    "fit",
    "fit_errors",
    "thorough_fit",
]
