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
   refined by :func:`scipy.optimize.least_squares` under the chosen metric, with bounds and an
   analytic Jacobian: through the linear structure for the colours and through analytic
   derivatives of the basis for the scalars (:mod:`brdf_usd._fit_kernels` for GGX,
   Ashikhmin-Shirley and ABC; a model without a kernel falls back to central differences of its
   basis, the only finite differences used). It stops at a relative cost change of 1e-6: on the
   large residuals of the log metric Gauss-Newton converges linearly, and the last digits do not
   change the error. :func:`thorough_fit` is the slow reference: every sample, every start
   refined, tight tolerances.

The reported errors are computed on every sample inside the cut-off, not on the subsample;
``Fit.samples`` is the number of samples the solver used.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from .errors import ParameterValueError, choices
from .measured.base import MeasuredBrdf
from .models import MODELS
from .models.base import Model

#: Metric names, in the order :attr:`Fit.errors` reports them.
METRICS = ("log", "l2")
#: Samples with theta_h below this (degrees) are always kept when subsampling: the peak (for a
#: MERL table, its innermost theta_h row, ~14,000 bins inside the cut-off).
PEAK_DEG = 0.02
#: Number of non-peak samples the solver aims for.
TARGET_SAMPLES = 16_000
#: Samples of the coarse level that ranks and refines the starts before the final refinement.
COARSE_SAMPLES = 3_000
#: Trust-region solver of the refinement (``"lsmr"`` avoids an SVD of the tall Jacobian).
TR_SOLVER = "exact"
#: Number of theta_h strata (uniform in sqrt(theta_h)).
N_STRATA = 48


@dataclass(frozen=True)
class Fit:
    """A fitted model.

    Attributes
    ----------
    model : model name (a key of ``brdf_usd.MODELS``).
    metric : the metric the fit minimised (one of :data:`METRICS`).
    params : the fitted parameters (colours as 3-tuples, scalars as floats).
    errors : the fit's error under every metric, by metric name.
    samples : number of samples the solver used (after cut-off and subsampling).
    seconds : wall time of the fit.
    measured_sha256 : hash of the measured file the fit was made on, when known.
    """

    model: str
    metric: str
    params: dict
    errors: dict[str, float]
    samples: int
    seconds: float
    measured_sha256: str | None = None

    def to_dict(self) -> dict:
        """JSON-ready dict (colours as lists)."""
        return {
            "model": self.model,
            "metric": self.metric,
            "params": {k: (list(v) if isinstance(v, tuple | list) else v)
                       for k, v in self.params.items()},
            "errors": {k: float(v) for k, v in self.errors.items()},
            "samples": int(self.samples),
            "seconds": float(self.seconds),
            "measured_sha256": self.measured_sha256,
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Fit:
        """Inverse of :meth:`to_dict`; parameters are checked against the model's spec."""
        missing = [k for k in ("model", "metric", "params") if k not in d]
        if missing:
            raise ParameterValueError(
                f"fit record: missing {choices(missing)}; a fit needs 'model', 'metric' and "
                f"'params'"
            )
        model = MODELS[d["model"]]
        metric = _check_metric(d["metric"])
        params = model.check(d["params"])
        return cls(
            model=model.name,
            metric=metric,
            params=params,
            errors={k: float(v) for k, v in d.get("errors", {}).items()},
            samples=int(d.get("samples", 0)),
            seconds=float(d.get("seconds", 0.0)),
            measured_sha256=d.get("measured_sha256"),
        )


# -- data ---------------------------------------------------------------------------------


@dataclass
class _Data:
    """Samples the metrics run over: directions, their geometry, measured rho, weights."""

    wi: np.ndarray  # (n, 3)
    wo: np.ndarray  # (n, 3)
    ci: np.ndarray  # (n,) cos theta_i
    co: np.ndarray  # (n,) cos theta_o
    ch: np.ndarray  # (n,) cos theta_h
    cd: np.ndarray  # (n,) cos theta_d = wi . h
    y: np.ndarray  # (n, 3) measured rho, clamped at 0, 0 where unmeasured
    w: np.ndarray  # (n, 3) metric weight w_k / (3 sum_k w_k) where measured, else 0

    def __len__(self) -> int:
        return self.y.shape[0]

    @property
    def geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.ci, self.co, self.ch, self.cd

    @property
    def log_measured(self) -> np.ndarray:
        """ln(1 + cos_i rho_m) (n, 3), computed once."""
        v = self.__dict__.get("_log_measured")
        if v is None:
            v = self.__dict__["_log_measured"] = np.log1p(self.ci[:, None] * self.y)
        return v

    @property
    def directions(self) -> tuple[np.ndarray, np.ndarray]:
        """(wi, wo) (n, 3), gathered once."""
        v = self.__dict__.get("_directions")
        if v is None:
            v = self.__dict__["_directions"] = (np.asarray(self.wi), np.asarray(self.wo))
        return v

    def take(self, idx: np.ndarray, scale: np.ndarray | None = None) -> _Data:
        w = self.w[idx] if scale is None else self.w[idx] * scale[:, None]
        return _Data(self.wi[idx], self.wo[idx], self.ci[idx], self.co[idx], self.ch[idx],
                     self.cd[idx], self.y[idx], w)


def _check_metric(metric: str) -> str:
    if metric not in METRICS:
        raise ParameterValueError(
            f"unknown fit metric {metric!r}; valid metrics: {choices(METRICS)}"
        )
    return metric


def _prepare(measured: MeasuredBrdf, cutoff_deg: float) -> _Data:
    """Every sample inside the cut-off with a measured channel and a positive weight."""
    try:
        cutoff = float(cutoff_deg)
    except (TypeError, ValueError):
        cutoff = float("nan")
    if not (0.0 < cutoff <= 90.0):
        raise ParameterValueError(
            f"fit cutoff_deg: {cutoff_deg!r} is not an angle in (0, 90] degrees"
        )
    from . import _fit_kernels

    wi, wo = measured.directions
    cos_cut = np.cos(np.radians(cutoff)) if cutoff < 90.0 else 0.0
    weights = np.asarray(measured.weights, np.float64)
    idx, geo, y, w = _fit_kernels.prepare(
        wi, wo, weights, measured.valid, measured.coefficients, measured.factors, cos_cut
    )
    if idx.size == 0:
        where = measured.path or "measured BRDF"
        raise ParameterValueError(
            f"{where}: no measured samples inside the {cutoff:g} degree cut-off to fit"
        )
    w /= 3.0 * np.maximum(w.sum(axis=0, keepdims=True), 1e-300)
    return _Data(_Lazy(wi, idx), _Lazy(wo, idx), geo[0], geo[1], geo[2], geo[3], y, w)


class _Lazy:
    """``array[idx]``, gathered only when a model without a kernel needs the directions."""

    def __init__(self, array: np.ndarray, idx: np.ndarray):
        self.array, self.idx = array, idx

    def __getitem__(self, sel):
        return _Lazy(self.array, self.idx[sel])

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.array[self.idx], dtype=dtype)


def _subsample(d: _Data, rng: np.random.Generator, target: int, keep_peak: bool = True) -> _Data:
    """Stratified Poisson subsample over theta_h that keeps every peak sample (unbiased sums)."""
    n, n_strata, peak_deg = len(d), N_STRATA, (PEAK_DEG if keep_peak else 0.0)
    if n <= target:
        return d
    theta_h = np.arccos(d.ch)
    s = np.minimum((np.sqrt(theta_h / (np.pi / 2)) * n_strata).astype(np.intp), n_strata - 1)
    count = np.bincount(s, minlength=n_strata).astype(np.float64)
    mass = np.bincount(s, weights=d.w.sum(axis=1), minlength=n_strata)
    nonempty = max(int((count > 0).sum()), 1)
    quota = target * (0.5 / nonempty + 0.5 * mass / max(mass.sum(), 1e-300))
    prob = np.where(count > 0, np.minimum(1.0, quota / np.maximum(count, 1.0)), 1.0)
    p = prob[s]
    p[theta_h < np.radians(peak_deg)] = 1.0
    keep = np.flatnonzero(rng.random(n) < p)
    return d.take(keep, 1.0 / p[keep])


# -- metrics ------------------------------------------------------------------------------


def _residuals(metric: str, rho: np.ndarray, d: _Data) -> np.ndarray:
    """Unweighted residuals (n, 3) of a metric."""
    if metric == "l2":
        return (rho - d.y) * np.sqrt(d.ci * d.co)[:, None]
    return np.log1p(d.ci[:, None] * rho) - d.log_measured


def _errors(rho: np.ndarray, d: _Data) -> dict[str, float]:
    return {m: float(np.sqrt(np.sum(d.w * _residuals(m, rho, d) ** 2))) for m in METRICS}


def _errors_fused(prob: _Problem, params: Mapping, d: _Data) -> dict[str, float]:
    """:func:`_errors` of the model at ``params`` in one fused pass (kernel models only)."""
    from . import _fit_kernels

    b, o = prob.kernel(params, d.geometry, False)
    x = np.asarray(prob.model.to_linear(params), float)
    log_sum, l2_sum = _fit_kernels.error_sums(b, o, x, d.y, d.w, d.ci, d.co)
    return {"log": float(np.sqrt(log_sum)), "l2": float(np.sqrt(l2_sum))}


def fit_errors(
    measured: MeasuredBrdf, model: str | Model, params: Mapping, cutoff_deg: float = 80.0
) -> dict[str, float]:
    """Error of a model with given parameters against a measurement, under every metric.

    Parameters
    ----------
    measured : the measured BRDF.
    model : model name or :class:`~brdf_usd.models.base.Model`.
    params : model parameters (missing ones take their defaults).
    cutoff_deg : grazing cut-off: samples with theta_i or theta_o above it are left out.

    Returns
    -------
    dict from metric name (:data:`METRICS`) to error, as defined in this module's docstring.
    """
    m = MODELS[model] if isinstance(model, str) else model
    p = m.check(params)
    d = _prepare(measured, cutoff_deg)
    return _errors(m.evaluate(p, np.asarray(d.wi), np.asarray(d.wo)), d)


# -- parameter plumbing -------------------------------------------------------------------


class _Problem:
    """A model's parameters split into linear unknowns x (K, 3) and transformed scalars u (S,)."""

    def __init__(self, model: Model):
        self.model = model
        self.scalars = [model.parameter(n) for n in model.scalar_names]
        self.log = np.array([p.space == "log" and p.bounds[0] > 0 for p in self.scalars])
        lo = np.array([p.bounds[0] for p in self.scalars], float)
        hi = np.array([p.bounds[1] for p in self.scalars], float)
        self.u_lo = np.where(self.log, np.log(np.where(self.log, lo, 1.0)), lo)
        self.u_hi = np.where(self.log, np.log(np.where(self.log, hi, 1.0)), hi)
        self.base = model.check({})
        x0 = np.asarray(model.to_linear(self.base), float)
        self.K = x0.shape[0]
        self.x_lo, self.x_hi = self._linear_bounds()
        self.kernel = _kernel(model.name)

    def _linear_bounds(self):
        """Box hull of x over the corners of the colour parameters' bounds (per channel).

        For models whose linear unknowns are their colours (GGX, ABC) this is exactly the colour
        bounds; for Ashikhmin-Shirley (x = [Rd (1 - Rs), Rs]) it is the hull [0, 1]^2, and the
        colours found are clipped into their bounds by :meth:`params`.
        """
        m = self.model
        names = m.colour_names
        xs = []
        for corner in itertools.product((0, 1), repeat=len(names)):
            p = dict(self.base)
            for n, c in zip(names, corner, strict=True):
                p[n] = (float(m.parameter(n).bounds[c]),) * 3
            xs.append(np.asarray(m.to_linear(p), float))
        xs = np.array(xs)
        return xs.min(axis=0), xs.max(axis=0)

    def theta(self, u: np.ndarray) -> np.ndarray:
        return np.where(self.log, np.exp(u), u)

    def dtheta_du(self, u: np.ndarray) -> np.ndarray:
        return np.where(self.log, np.exp(u), 1.0)

    def scalar_params(self, u: np.ndarray) -> dict:
        t = np.clip(self.theta(np.clip(u, self.u_lo, self.u_hi)),
                    [p.bounds[0] for p in self.scalars], [p.bounds[1] for p in self.scalars])
        return {**self.base, **{p.name: float(v) for p, v in zip(self.scalars, t, strict=True)}}

    def u_of(self, params: Mapping) -> np.ndarray:
        t = np.array([float(params[p.name]) for p in self.scalars])
        return np.where(self.log, np.log(np.where(self.log, t, 1.0)), t)

    def basis(self, u: np.ndarray, d: _Data):
        """basis (n, K), offset (n, 3)."""
        if self.kernel is not None:
            b, o = self.kernel(self.scalar_params(u), d.geometry, False)[:2]
        else:
            b, o = self.model.linear_basis(self.scalar_params(u), *d.directions)
        o = np.broadcast_to(o[..., None] if o.ndim == 1 else o, (len(d), 3))
        return b, o

    def basis_derivatives(self, u: np.ndarray, d: _Data):
        """basis (n,K), offset (n,3), d basis / du (n,K,S), d offset / du (n,3,S)."""
        p = self.scalar_params(u)
        if self.kernel is not None:
            b, o, db, do = self.kernel(p, d.geometry, True)
            o = np.broadcast_to(o[..., None] if o.ndim == 1 else o, (len(d), 3))
            do = np.broadcast_to(do[:, None, :] if do.ndim == 2 else do, (len(d), 3, len(u)))
        else:
            # No analytic derivative for this model: central differences of the basis in u.
            b, o = self.basis(u, d)
            db = np.empty((*b.shape, len(u)))
            do = np.empty((*o.shape, len(u)))
            for j in range(len(u)):
                h = 1e-5 * max(1.0, abs(u[j]))
                up, dn = u.copy(), u.copy()
                up[j] = min(u[j] + h, self.u_hi[j])
                dn[j] = max(u[j] - h, self.u_lo[j])
                bp, op = self.basis(up, d)
                bm, om = self.basis(dn, d)
                step = up[j] - dn[j]
                db[..., j] = (bp - bm) / step
                do[..., j] = (op - om) / step
            return b, o, db, do
        return b, o, db * self.dtheta_du(u), do * self.dtheta_du(u)

    def params(self, x: np.ndarray, u: np.ndarray) -> dict:
        p = self.model.from_linear(self.scalar_params(u), x)
        out = {}
        for name, value in p.items():
            spec = self.model.parameter(name)
            arr = np.clip(np.asarray(value, float), *spec.bounds)
            out[name] = tuple(float(v) for v in arr) if spec.kind == "colour" else float(arr)
        return self.model.check(out)


# -- variable projection ------------------------------------------------------------------


def _box_lsq(G: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin_x x'Gx - 2 b'x over lo <= x <= hi, per channel; G (3,K,K), b/lo/hi (3,K).

    Exact for the small K of BRDF models: enumerate every active set (each unknown free, at its
    lower or at its upper bound), solve the free unknowns, keep the best feasible candidate.
    """
    C, K = b.shape
    best = np.clip(np.zeros((C, K)), lo, hi)
    best_f = np.einsum("ck,ckl,cl->c", best, G, best) - 2 * np.einsum("ck,ck->c", b, best)
    scale = np.maximum(np.einsum("ckk->ck", G).max(axis=1), 1e-300)
    for states in itertools.product((0, 1, 2), repeat=K):
        st = np.array(states)
        free = st == 0
        x = np.where(st == 1, lo, np.where(st == 2, hi, 0.0))
        if np.any(~np.isfinite(x[:, ~free])):
            continue
        if free.any():
            Gf = G[:, free][:, :, free] + 1e-12 * scale[:, None, None] * np.eye(int(free.sum()))
            rhs = b[:, free] - np.einsum("ckl,cl->ck", G[:, free][:, :, ~free], x[:, ~free])
            x[:, free] = np.linalg.solve(Gf, rhs[..., None])[..., 0]
        ok = np.all((x >= lo - 1e-12) & (x <= hi + 1e-12), axis=1)
        x = np.clip(x, lo, hi)
        f = np.einsum("ck,ckl,cl->c", x, G, x) - 2 * np.einsum("ck,ck->c", b, x)
        better = ok & (f < best_f)
        best = np.where(better[:, None], x, best)
        best_f = np.where(better, f, best_f)
    return best


class _Projection:
    """Weighted L2 objective over the scalars with the colours solved exactly."""

    def __init__(self, prob: _Problem, d: _Data, W: np.ndarray):
        self.prob, self.d, self.W = prob, d, W  # W (n, 3)

    def solve(self, b: np.ndarray, o: np.ndarray, W=None, y=None) -> np.ndarray:
        """x (K, 3) minimising sum W (b x + o - y)^2 within the bounds of x."""
        W = self.W if W is None else W
        r = (self.d.y if y is None else y) - o
        K = b.shape[1]
        G = ((b[:, :, None] * b[:, None, :]).reshape(-1, K * K).T @ W).T.reshape(3, K, K)
        g = (b.T @ (W * r)).T
        x = _box_lsq(G, g, self.prob.x_lo.T, self.prob.x_hi.T)
        return x.T  # (K, 3)

    def value(self, u: np.ndarray, metric: str = "l2") -> tuple[float, np.ndarray]:
        """(objective, x) at scalars ``u``: the projected L2 objective, or for "log" the log
        metric after one Gauss-Newton step of the colours from the projected solution."""
        b, o = self.prob.basis(u, self.d)
        x = self.solve(b, o)
        if metric == "l2":
            r = b @ x + o - self.d.y
            return float(np.sum(self.W * r * r)), x
        d = self.d
        ci = d.ci[:, None]
        rho = np.maximum(b @ x + o, 0.0)
        s = ci / (1.0 + ci * rho)
        r = np.log1p(ci * rho) - d.log_measured
        x = self.solve(b, o, d.w * s * s, rho - r / s)
        rho = np.maximum(b @ x + o, 0.0)
        r = np.log1p(ci * rho) - d.log_measured
        return float(np.sum(d.w * r * r)), x


def _starts(prob: _Problem, n: int, rng: np.random.Generator) -> np.ndarray:
    """Start points in u: a grid for one scalar, a scrambled Sobol design plus the defaults."""
    S = len(prob.scalars)
    if S == 0:
        return np.zeros((1, 0))
    if S == 1:
        t = ((np.arange(n) + 0.5) / n)[:, None]
    else:
        from scipy.stats import qmc

        m = max(int(np.ceil(np.log2(max(n, 2)))), 1)
        t = qmc.Sobol(S, scramble=True, seed=rng).random_base2(m)
        t = np.vstack([t, (prob.u_of(prob.base) - prob.u_lo) / (prob.u_hi - prob.u_lo)])
    return prob.u_lo + t * (prob.u_hi - prob.u_lo)


def _pick(starts: np.ndarray, values: np.ndarray, k: int) -> list[int]:
    """The ``k`` best starts, for one scalar only the grid's local minima (distinct basins)."""
    order = [int(i) for i in np.argsort(values)]
    if k >= len(values):
        return order  # every start (the thorough search)
    if starts.shape[1] == 1 and len(values) > 2:
        v = np.concatenate([[np.inf], values, [np.inf]])
        local = set(np.flatnonzero((v[1:-1] <= v[:-2]) & (v[1:-1] <= v[2:])).tolist())
        order = [i for i in order if i in local]
    return order[: max(k, 1)]


def _refine(prob: _Problem, d: _Data, metric: str, x0: np.ndarray, u0: np.ndarray,
            max_nfev: int, tol: float = 1e-9) -> tuple[float, np.ndarray, np.ndarray]:
    """Refine colours and scalars together under ``metric`` with bounded least squares.

    Residuals over (sample, channel): ``sqrt(w cos_i cos_o) (rho_f - rho_m)`` for "l2",
    ``sqrt(w) (ln(1 + cos_i rho_f) - ln(1 + cos_i rho_m))`` for "log". Jacobian, analytic:
    ``d r / d x[k, c] = s basis_k`` on channel c and ``d r / d u_j = s (sum_k d basis_k / d u_j
    x[k, c] + d offset_c / d u_j)``, with ``s = sqrt(w cos_i cos_o)`` or
    ``sqrt(w) cos_i / (1 + cos_i rho_f)``.
    """
    from scipy.optimize import least_squares

    K, S, n = prob.K, len(u0), len(d)
    lo = np.concatenate([prob.x_lo.ravel(), prob.u_lo])
    hi = np.concatenate([prob.x_hi.ravel(), prob.u_hi])
    z0 = np.clip(np.concatenate([np.asarray(x0, float).ravel(), u0]), lo, hi)
    ci = d.ci[:, None]
    if metric == "l2":
        sw = np.sqrt(d.w * (d.ci * d.co)[:, None])
        target = sw * d.y
    else:
        sw = np.sqrt(d.w)
        target = d.log_measured
        floor = -0.5 / ci  # keeps 1 + cos_i rho > 0 while a step explores negative values
    chan = np.arange(3)
    cache: dict = {}

    def terms(z):
        key = z.tobytes()
        if cache.get("key") != key:
            b, o, db, do = prob.basis_derivatives(z[K * 3:], d)
            x = z[: K * 3].reshape(K, 3)
            rho = b @ x + o
            if metric == "log":
                rho = np.maximum(rho, floor)
            cache.update(key=key, b=b, db=db, do=do, x=x, rho=rho)
        return cache

    def fun(z):
        t = terms(z)
        if metric == "l2":
            return (sw * t["rho"] - target).ravel()
        return (sw * (np.log1p(ci * t["rho"]) - target)).ravel()

    def jac(z):
        t = terms(z)
        s = sw if metric == "l2" else sw * ci / (1.0 + ci * t["rho"])  # (n, 3)
        J = np.zeros((n, 3, K * 3 + S))
        for k in range(K):
            J[:, chan, k * 3 + chan] = s * t["b"][:, k, None]
        if S:
            dr = np.einsum("nks,kc->ncs", t["db"], t["x"]) + t["do"]
            J[:, :, K * 3:] = s[:, :, None] * dr
        return J.reshape(n * 3, K * 3 + S)

    res = least_squares(fun, z0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac",
                        tr_solver=TR_SOLVER, max_nfev=max_nfev, xtol=tol, ftol=tol, gtol=tol)
    z = res.x
    return float(np.sum(res.fun**2)), z[: K * 3].reshape(K, 3), z[K * 3:]


def _solve(prob: _Problem, d: _Data, metric: str, rng: np.random.Generator, *,
           n_starts: int, polish: int, max_nfev: int, coarse: int,
           tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Best (x, u): projected multi-start and refinement of the best starts on a coarse
    subsample (``coarse`` samples; all of ``d`` when 0), then refinement of the winner on ``d``."""
    c = _subsample(d, rng, coarse, keep_peak=False) if coarse else d
    if metric == "l2":
        W = c.w * (c.ci * c.co)[:, None]
    else:  # first-order expansion of the log residual around the measurement
        W = c.w * (c.ci[:, None] / (1.0 + c.ci[:, None] * c.y)) ** 2
    proj = _Projection(prob, c, W)
    starts = _starts(prob, n_starts, rng)
    found = [proj.value(u, metric) for u in starts]
    values = np.array([f for f, _ in found])
    best = None
    coarse_tol = (max(tol, 1e-6), min(max_nfev, 20)) if c is not d else (tol, max_nfev)
    for i in _pick(starts, values, polish):
        f, x, u = _refine(prob, c, metric, found[i][1], starts[i], coarse_tol[1], coarse_tol[0])
        if best is None or f < best[0]:
            best = (f, x, u)
    _, x, u = best
    if c is not d:  # re-project the colours on the full subsample, then refine everything
        Wd = d.w * ((d.ci * d.co)[:, None] if metric == "l2"
                    else (d.ci[:, None] / (1.0 + d.ci[:, None] * d.y)) ** 2)
        x2 = _Projection(prob, d, Wd).value(u, metric)[1]
        _, x, u = _refine(prob, d, metric, x2, u, max_nfev, tol)
    return x, u


def _run(measured, model, metric, cutoff_deg, seed, *, target=None, n_starts=12,
         polish=6, max_nfev=40, coarse=COARSE_SAMPLES, tol=1e-6) -> Fit:
    t0 = time.perf_counter()
    metric = _check_metric(metric)
    m = MODELS[model] if isinstance(model, str) else model
    rng = np.random.default_rng(seed)
    full = _prepare(measured, cutoff_deg)
    target = TARGET_SAMPLES if target is None else target
    d = _subsample(full, rng, target) if target else full
    prob = _Problem(m)
    x, u = _solve(prob, d, metric, rng, n_starts=n_starts, polish=polish, max_nfev=max_nfev,
                  coarse=coarse if len(d) > 1.5 * coarse else 0, tol=tol)
    params = prob.params(x, u)
    if prob.kernel is not None:
        errors = _errors_fused(prob, params, full)
    else:
        errors = _errors(m.evaluate(params, np.asarray(full.wi), np.asarray(full.wo)), full)
    return Fit(m.name, metric, params, errors, len(d), time.perf_counter() - t0)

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
    with _one_blas_thread():
        return _run(measured, model, metric, cutoff_deg, seed)


def _one_blas_thread():
    """BLAS (OpenBLAS under numpy and scipy) on one thread: the solver's SVDs are small, and
    two BLAS threads per fit only fight for the cores (2.9-3.4x slower on two cores)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1, user_api="blas")


def thorough_fit(
    measured: MeasuredBrdf, model: str = "ggx", metric: str = "log", *,
    cutoff_deg: float = 80.0, seed: int = 0, n_starts: int = 32, target: int = 0,
) -> Fit:
    """A slow reference search: every sample (``target=0``; else that many), a long refinement
    from *every* start (no ranking), to check that :func:`fit` finds the optimum."""
    with _one_blas_thread():
        return _run(measured, model, metric, cutoff_deg, seed, target=target,
                    n_starts=n_starts, polish=10**9, max_nfev=200, coarse=0, tol=1e-10)


def error_table(paths, models=("ggx", "ashikhmin_shirley", "abc")) -> str:
    """A markdown table of fit errors: per material and model, the log error of the log fit and
    the L2 error of the L2 fit (``python -m brdf_usd.fit --table FILE...`` prints it)."""
    from pathlib import Path

    from .measured import load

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


def _kernel(name: str) -> Callable | None:
    """The analytic basis/derivative kernel of a model, if :mod:`._fit_kernels` has one."""
    from . import _fit_kernels

    return _fit_kernels.KERNELS.get(name)


class _CallableModule(type(__import__("sys"))):
    """``brdf_usd.fit`` names both this module and :func:`fit`: importing the submodule makes
    Python set the package attribute to the module, so the module itself calls :func:`fit`."""

    def __call__(self, *args, **kwargs) -> Fit:
        return fit(*args, **kwargs)


__import__("sys").modules[__name__].__class__ = _CallableModule


if __name__ == "__main__":  # python -m brdf_usd.fit --table FILE...
    import sys

    args = sys.argv[1:]
    if not args or args[0] != "--table" or len(args) < 2:
        sys.exit("usage: python -m brdf_usd.fit --table FILE [FILE...]")
    print(error_table(args[1:]))
