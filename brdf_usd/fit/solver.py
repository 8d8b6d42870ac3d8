"""The fit solver: variable projection of the colours, multi-start, joint refinement (steps 2-4).

The method is in :mod:`brdf_usd.fit`'s docstring; the analytic basis derivatives are in
:mod:`._kernels`.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..models import resolve
from .energy import ENERGY_ERROR, Budget, _dense_rows, _Rows
from .metrics import _check_metric, _errors, _errors_fused, _residuals
from .problem import _box_lsq, _Data, _prepare, _Problem
from .result import Fit
from .sampling import TARGET_SAMPLES, _subsample

log = logging.getLogger("brdf_usd.fit")

#: Samples of the coarse level that ranks and refines the starts before the final refinement.
COARSE_SAMPLES = 3_000
#: Trust-region subproblem solver of the refinement: one SVD of the Jacobian per iteration
#: (:mod:`._trf`, SciPy's ``tr_solver="exact"``).
TR_SOLVER = "exact"


# -- variable projection ------------------------------------------------------------------


class _Projection:
    """Weighted L2 objective over the scalars with the colours solved exactly (within the
    energy constraints of ``budget`` when given, at its albedo rows ``rows``)."""

    def __init__(self, prob: _Problem, d: _Data, W: np.ndarray, budget: Budget | None = None,
                 rows: str = "coarse"):
        self.prob, self.d, self.W = prob, d, W  # W (n, 3)
        self.budget, self.rows = budget, rows
        self.albedo: tuple | None = None  # albedo rows (alpha, alpha_o, hemispherical weights)

    def solve(self, b: np.ndarray, o: np.ndarray, W=None, y=None, band=None) -> np.ndarray:
        """x (K, 3) minimising sum W (b x + o - y)^2 within the bounds of x (and the budget's
        constraints, with the hemispherical albedo in ``band`` when given)."""
        W = self.W if W is None else W
        r = (self.d.y if y is None else y) - o
        K = b.shape[1]
        G = ((b[:, :, None] * b[:, None, :]).reshape(-1, K * K).T @ W).T.reshape(3, K, K)
        g = (b.T @ (W * r)).T
        if self.budget is not None:
            return self.budget.solve(G, g, *self.albedo, band=band)
        x = _box_lsq(G, g, self.prob.x_lo.T, self.prob.x_hi.T)
        return x.T  # (K, 3)

    def at(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """basis, offset at ``u`` (and the albedo rows of the constraints there)."""
        if self.budget is not None:
            rows = getattr(self.budget, self.rows)
            self.albedo = (*rows.albedo_basis(self.prob, u), self.budget.v)
        return self.prob.basis(u, self.d)

    def value(self, u: np.ndarray, metric: str = "l2", steps: int = 1
              ) -> tuple[float, np.ndarray]:
        """(objective, x) at scalars ``u``: the projected L2 objective, or for "log" the log
        metric after ``steps`` Gauss-Newton steps of the colours from the projected solution."""
        b, o = self.at(u)
        x = self.solve(b, o)
        if metric == "l2":
            r = b @ x + o - self.d.y
            return float(np.sum(self.W * r * r)), x
        return self.log_steps(b, o, x, steps)

    def log_steps(self, b, o, x, steps: int, band=None) -> tuple[float, np.ndarray]:
        """Gauss-Newton steps of the colours under the log metric from ``x``."""
        d = self.d
        ci = d.ci[:, None]
        for _ in range(steps):
            rho = np.maximum(b @ x + o, 0.0)
            s = ci / (1.0 + ci * rho)
            r = np.log1p(ci * rho) - d.log_measured
            x = self.solve(b, o, d.w * s * s, rho - r / s, band)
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


def _objective(prob: _Problem, d: _Data, metric: str, x0: np.ndarray, u0: np.ndarray,
               budget: Budget | None = None):
    """(fun, jac, z0, lo, hi) of the joint refinement over z = (x flattened, u).

    Residuals over (sample, channel): ``sqrt(w cos_i cos_o) (rho_f - rho_m)`` for "l2",
    ``sqrt(w) (ln(1 + cos_i rho_f) - ln(1 + cos_i rho_m))`` for "log". Jacobian, analytic:
    ``d r / d x[k, c] = s basis_k`` on channel c and ``d r / d u_j = s (sum_k d basis_k / d u_j
    x[k, c] + d offset_c / d u_j)``, with ``s = sqrt(w cos_i cos_o)`` or
    ``sqrt(w) cos_i / (1 + cos_i rho_f)``. With a ``budget``, its penalty residuals
    (:meth:`Budget.penalties`) follow: the scalars move toward where the constraints hold.
    """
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
            if budget is not None:
                cache["pen"] = budget.penalties(x, z[K * 3:])
        return cache

    def fun(z):
        t = terms(z)
        if metric == "l2":
            r = (sw * t["rho"] - target).ravel()
        else:
            r = (sw * (np.log1p(ci * t["rho"]) - target)).ravel()
        if budget is None:
            return r
        return np.concatenate([r, t["pen"][0]])

    def jac(z):
        t = terms(z)
        s = sw if metric == "l2" else sw * ci / (1.0 + ci * t["rho"])  # (n, 3)
        J = np.zeros((n, 3, K * 3 + S))
        for k in range(K):
            J[:, chan, k * 3 + chan] = s * t["b"][:, k, None]
        if S:
            dr = np.einsum("nks,kc->ncs", t["db"], t["x"]) + t["do"]
            J[:, :, K * 3:] = s[:, :, None] * dr
        J = J.reshape(n * 3, K * 3 + S)
        if budget is None:
            return J
        return np.concatenate([J, t["pen"][1]])

    return fun, jac, z0, lo, hi


def _refine(prob: _Problem, d: _Data, metric: str, x0: np.ndarray, u0: np.ndarray,
            max_nfev: int, tol: float = 1e-9, budget: Budget | None = None
            ) -> tuple[float, np.ndarray, np.ndarray]:
    """Refine colours and scalars together under ``metric`` with bounded least squares
    (:func:`._trf.least_squares`, SciPy's Trust Region Reflective solver, on
    :func:`_objective`); (cost, x, u)."""
    from ._trf import least_squares

    fun, jac, z0, lo, hi = _objective(prob, d, metric, x0, u0, budget)
    z, r = least_squares(fun, z0, jac, lo, hi, max_nfev=max_nfev, ftol=tol, xtol=tol, gtol=tol)
    K = prob.K
    return float(np.sum(r**2)), z[: K * 3].reshape(K, 3), z[K * 3:]


def _settle(prob: _Problem, d: _Data, metric: str, x: np.ndarray, u: np.ndarray,
            budget: Budget, energy_error: float) -> np.ndarray:
    """The colours at ``u``, exactly plausible at the physics module's quadrature, and as close
    to the measurement's energy as ``energy_error`` allows (step 5).

    Gauss-Newton steps of the constrained projection on the fine rows give the plausible
    colours x_p, and with the energy band x_e. Per channel, x_e is kept where its error is at
    most ``1 + energy_error`` times x_p's; elsewhere the band's target moves from x_p's energy
    toward x_e's as far as that error allows (bisection). The result is checked on the dense
    grid of incident angles (:data:`~brdf_usd.physics.DENSE_THETA_I`, by the physics module's
    quadrature: the albedo rows of the model's basis at ``u``, which does not change here); any
    angle found above 1 joins the rows, and the colours are solved again.
    """
    from ..physics import DENSE_THETA_I, model_albedo

    W = d.w * ((d.ci * d.co)[:, None] if metric == "l2"
               else (d.ci[:, None] / (1.0 + d.ci[:, None] * d.y)) ** 2)
    proj = _Projection(prob, d, W, budget, "fine")
    b, o = proj.at(u)

    def colours(x, band=None, steps=3):
        if metric == "l2":
            return proj.solve(b, o, band=band)
        return proj.log_steps(b, o, x, steps, band)[1]

    def cost(x):  # per channel
        return np.sum(d.w * _residuals(metric, np.maximum(b @ x + o, 0.0), d) ** 2, axis=0)

    def energy(x):
        alpha, alpha_o, v = proj.albedo
        return v @ (alpha @ x + alpha_o)

    def settle(x):
        x_p = colours(x)
        if not energy_error > 0 or budget.measured is None:
            return x_p
        x_e = colours(x_p, (budget.lo, budget.hi))
        # where the band is out of reach of plausible colours at these scalars, the nearest
        # energy lies at a corner (F0 = 0 under a grazing-Fresnel floor): keep x_p
        h = energy(x_e)
        reach = (h >= budget.lo * (1 - 1e-6)) & (h <= budget.hi * (1 + 1e-6))
        x_e = np.where(reach, x_e, x_p)
        limit = (1.0 + energy_error) ** 2 * cost(x_p)
        keep = cost(x_e) <= limit * (1 + 1e-12)
        if keep.all():
            return x_e
        h_p, h_e = energy(x_p), energy(x_e)
        good, bad = keep.astype(float), np.ones(3)  # fraction of the way from h_p to h_e
        best = np.where(keep, x_e, x_p)
        for _ in range(8):
            t = np.where(keep, 1.0, 0.5 * (good + bad))
            h = h_p + t * (h_e - h_p)
            x_t = colours(best, (h, h), 1)
            ok = cost(x_t) <= limit
            best = np.where(ok & ~keep, x_t, best)
            good, bad = np.where(ok, t, good), np.where(ok, bad, t)
        return best

    dense = _dense_rows().albedo_basis(prob, u) if prob.kernel is not None else None
    for _ in range(3):
        x = settle(x)
        if dense is not None:
            a = dense[0] @ x + dense[1]
        else:
            a = model_albedo(prob.model, prob.params(x, u), DENSE_THETA_I)
        over = a.max(axis=1) > 1.0
        if not over.any():
            break
        theta = DENSE_THETA_I[over]
        if dense is not None:
            extra = dense[0][over], dense[1][over]
        else:
            extra = _Rows(theta, None).albedo_basis(prob, u)
        alpha, alpha_o, v = proj.albedo
        proj.albedo = (np.concatenate([alpha, extra[0]]), np.concatenate([alpha_o, extra[1]]),
                       np.concatenate([v, np.zeros(theta.size)]))
    return x


def _solve(prob: _Problem, d: _Data, metric: str, rng: np.random.Generator, *,
           n_starts: int, polish: int, max_nfev: int, coarse: int,
           tol: float, budget: Budget | None = None, energy_error: float = 0.0
           ) -> tuple[np.ndarray, np.ndarray]:
    """Best (x, u): projected multi-start and refinement of the best starts on a coarse
    subsample (``coarse`` samples; all of ``d`` when 0), then refinement of the winner on ``d``."""
    c = _subsample(d, rng, coarse, keep_peak=False) if coarse else d
    if metric == "l2":
        W = c.w * (c.ci * c.co)[:, None]
    else:  # first-order expansion of the log residual around the measurement
        W = c.w * (c.ci[:, None] / (1.0 + c.ci[:, None] * c.y)) ** 2
    proj = _Projection(prob, c, W)  # the starts are ranked within the box alone
    starts = _starts(prob, n_starts, rng)
    found = [proj.value(u, metric) for u in starts]
    values = np.array([f for f, _ in found])
    best = None
    coarse_tol = (max(tol, 1e-6), min(max_nfev, 20)) if c is not d else (tol, max_nfev)
    for i in _pick(starts, values, polish):
        f, x, u = _refine(prob, c, metric, found[i][1], starts[i], coarse_tol[1], coarse_tol[0],
                          budget)
        if best is None or f < best[0]:
            best = (f, x, u)
    _, x, u = best
    if c is not d:  # re-project the colours on the full subsample, then refine everything
        Wd = d.w * ((d.ci * d.co)[:, None] if metric == "l2"
                    else (d.ci[:, None] / (1.0 + d.ci[:, None] * d.y)) ** 2)
        x2 = _Projection(prob, d, Wd, budget).value(u, metric)[1]
        _, x, u = _refine(prob, d, metric, x2, u, max_nfev, tol, budget)
    if budget is not None:
        x = _settle(prob, d, metric, x, u, budget, energy_error)
    return x, u


def _run(measured, model, metric, cutoff_deg, seed, *, target=None, n_starts=12,
         polish=6, max_nfev=40, coarse=COARSE_SAMPLES, tol=1e-6,
         energy_error=ENERGY_ERROR) -> Fit:
    t0 = time.perf_counter()
    metric = _check_metric(metric)
    m = resolve(model)
    rng = np.random.default_rng(seed)
    full = _prepare(measured, cutoff_deg)
    target = TARGET_SAMPLES if target is None else target
    d = _subsample(full, rng, target) if target else full
    prob = _Problem(m)
    budget = Budget(measured, prob)
    if budget.overbright is not None:
        a, c, theta = budget.overbright
        log.warning("%s reflects more light than it receives (directional albedo %.3f in "
                    "channel %s at theta_i %.0f degrees): fitting the closest plausible %s model",
                    getattr(measured, "path", None) or "the measured BRDF", a, "rgb"[c], theta,
                    m.name)
    x, u = _solve(prob, d, metric, rng, n_starts=n_starts, polish=polish, max_nfev=max_nfev,
                  coarse=coarse if len(d) > 1.5 * coarse else 0, tol=tol, budget=budget,
                  energy_error=energy_error)
    params = prob.params(x, u)
    if prob.kernel is not None:
        errors = _errors_fused(prob, params, full)
    else:
        errors = _errors(m.evaluate(params, np.asarray(full.wi), np.asarray(full.wo)), full)
    return Fit(m.name, metric, params, errors, len(d), time.perf_counter() - t0)


def _one_blas_thread():
    """BLAS (OpenBLAS under numpy and scipy) on one thread: the solver's SVDs are small, and
    two BLAS threads per fit only fight for the cores (2.9-3.4x slower on two cores)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1, user_api="blas")
