"""What the fit solves: the samples it runs over (:class:`_Data`, from :func:`_prepare`) and a
model's parameters split into linear unknowns and transformed scalars (:class:`_Problem`), with
the exact box-bounded solve of the linear unknowns (:func:`_box_lsq`).

The metrics (:mod:`.metrics`), the subsampling (:mod:`.sampling`), the energy budget
(:mod:`.energy`) and the solver (:mod:`.solver`) all read these types; this module imports none
of them.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterValueError
from ..measured.base import MeasuredBrdf
from ..models.base import Model

# -- the samples --------------------------------------------------------------------------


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

    def slice(self, lo: int, hi: int) -> _Data:
        """Samples [lo, hi) (views)."""
        return _Data(self.wi[lo:hi], self.wo[lo:hi], self.ci[lo:hi], self.co[lo:hi],
                     self.ch[lo:hi], self.cd[lo:hi], self.y[lo:hi], self.w[lo:hi])

    def take(self, idx: np.ndarray, scale: np.ndarray | None = None) -> _Data:
        w = self.w[idx] if scale is None else self.w[idx] * scale[:, None]
        return _Data(self.wi[idx], self.wo[idx], self.ci[idx], self.co[idx], self.ch[idx],
                     self.cd[idx], self.y[idx], w)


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
    from . import _kernels as _fit_kernels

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
        self.kernel = _kernel(model.kernel)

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

    def basis(self, u: np.ndarray, d: _Data, broadcast: bool = True):
        """basis (n, K), offset (n, 3) (with ``broadcast=False`` as the model gives it: (n,)
        or (n, 3))."""
        if self.kernel is not None:
            b, o = self.kernel(self.scalar_params(u), d.geometry, False)[:2]
        else:
            b, o = self.model.linear_basis(self.scalar_params(u), *d.directions)
        if broadcast:
            o = np.broadcast_to(o[..., None] if o.ndim == 1 else o, (len(d), 3))
        return b, o

    def basis_derivatives(self, u: np.ndarray, d: _Data, broadcast: bool = True):
        """basis (n,K), offset (n,3), d basis / du (n,K,S), d offset / du (n,3,S) (with
        ``broadcast=False`` the offset's as the model gives it: (n,) and (n, S), or with the
        channel axis)."""
        p = self.scalar_params(u)
        if self.kernel is not None:
            b, o, db, do = self.kernel(p, d.geometry, True)
            if broadcast:
                o = np.broadcast_to(o[..., None] if o.ndim == 1 else o, (len(d), 3))
                do = np.broadcast_to(do[:, None, :] if do.ndim == 2 else do,
                                     (len(d), 3, len(u)))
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
            # + 0.0: a value clipped at a zero bound is 0, never -0 (which JSON and USD show)
            arr = np.clip(np.asarray(value, float), *spec.bounds) + 0.0
            out[name] = tuple(float(v) for v in arr) if spec.kind == "colour" else float(arr)
        return self.model.check(out)


def _kernel(name: str | None) -> Callable | None:
    """The analytic basis/derivative kernel of a model, if :mod:`._kernels` has one."""
    from . import _kernels as _fit_kernels

    return _fit_kernels.KERNELS.get(name)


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
