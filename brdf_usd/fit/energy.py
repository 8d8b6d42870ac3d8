"""The energy constraints of a fit: plausible at every incident angle, and the measurement's
hemispherical albedo (step 5 of the solver, :mod:`brdf_usd.fit`'s docstring).

At given scalar parameters u a model is linear in its colours x (K, 3), per channel, and so is
its directional albedo: ``a_c(theta) = sum_k alpha_k(theta; u) x[k, c] + alpha_o,c(theta; u)``
with alpha the albedos of the basis functions and of the offset. Both constraints are then
linear in x, per channel c:

- plausible: ``a_c(theta) <= 1`` at every incident angle theta;
- energy: ``(1 - ENERGY_TOLERANCE) H_c <= sum_j v_j a_c(theta_j) <= (1 + ENERGY_TOLERANCE) H_c``
  with H the measurement's hemispherical albedo and (theta_j, v_j) the quadrature of
  :func:`brdf_usd.physics.incidence_quadrature`. Where no plausible x reaches that band (the
  measurement itself reflects more than it receives, or the model's own floor, such as the
  grazing Fresnel of Schlick's F0 = 0, lies above it) the band is moved to the nearest energy
  a plausible x has, and the solver's last step (``solver._settle``) keeps that channel's
  plausible fit instead: the nearest energy is a corner such as F0 = 0.

The colours are found by :func:`constrained_lsq` (a small quadratic program, solved exactly);
the scalars feel the constraints through penalty residuals of the refinement (:class:`Budget`).
"""

from __future__ import annotations

import itertools
import weakref
from functools import lru_cache

import numpy as np

from ..physics import (
    ALBEDO_TOLERANCE,
    DENSE_THETA_I,
    angle_constant,
    hemisphere_quadrature,
    incidence_quadrature,
    measured_albedo,
    share_angles,
)
from .problem import _box_lsq, _Data, _Lazy

#: The fit's hemispherical albedo lies within this relative distance of the measurement's...
ENERGY_TOLERANCE = 0.05
#: ... where that costs at most this relative increase of the fit's error (per channel);
#: otherwise it moves toward the measurement's as far as this allows.
ENERGY_ERROR = 0.08
#: Quadrature resolution (alpha cells, azimuth nodes) of the albedo rows inside the solver's
#: iterations; the final colours use the default resolution of :mod:`brdf_usd.physics`.
SOLVER_RESOLUTION = (16, 12)
#: The refinement keeps the albedo this far below 1 (the final colours meet 1 exactly).
MARGIN = 2e-3
#: Weight (square root) of the penalty residuals: an albedo 0.01 above 1 costs as much as a
#: log error of 0.01 * PENALTY.
PENALTY = 3.0


def _row_arrays(theta, wi, wo, w) -> tuple[np.ndarray, ...]:
    """(t_idx, flat, cos_i, cos_o, cos_h, cos_d, w, starts) of :class:`_Rows`: the nodes above
    the horizon with a positive weight, sorted by angle, their geometry and weights, and where
    each angle's nodes start."""
    keep = (w > 0) & (wo[..., 2] > 1e-9)
    flat = np.flatnonzero(keep)  # nodes sorted by angle
    t_idx = flat // keep.shape[1]
    # the geometry of np.sum(wi * wo, axis=-1) and the rest, node by node, without copies of
    # the (n, 3) directions: wi is one direction per angle (a one-shot process pays for
    # every fresh page it touches)
    wo = wo.reshape(-1, 3)
    wi = wi.reshape(-1, 3)
    ci = wi[t_idx, 2]
    co = np.take(wo[:, 2], flat)
    tmp = np.empty(flat.size)
    dot = np.multiply(wi[t_idx, 1], np.take(wo[:, 1], flat, out=tmp, mode="clip"))
    dot += np.multiply(ci, co, out=tmp)
    dot += np.multiply(wi[t_idx, 0], np.take(wo[:, 0], flat, out=tmp, mode="clip"), out=tmp)
    dot += 1.0
    dot *= 0.5
    cd = np.sqrt(np.maximum(dot, 1e-300, out=dot), out=dot)
    ch = np.divide(np.add(ci, co), np.multiply(cd, 2.0, out=tmp))
    np.clip(ch, -1.0, 1.0, out=ch)
    return (t_idx, flat, ci, co, ch, np.minimum(cd, 1.0, out=cd), w.reshape(-1)[flat],
            np.searchsorted(t_idx, np.arange(theta.size)))


class _Rows:
    """Albedo rows of a model at a set of incident angles: nodes as :class:`_Data` and the
    (T, n) matrix that integrates node values into directional albedos."""

    def __init__(self, theta: np.ndarray, resolution: tuple[int, int] | None):
        theta = np.asarray(theta, np.float64)
        wi, wo, w = hemisphere_quadrature(theta, *(resolution or ()))
        # kept in the array cache for the package's own angle sets only (not for the subsets
        # of DENSE_THETA_I that a fit's plausibility check picks)
        t_idx, flat, ci, co, ch, cd, self.w, self.starts = angle_constant(
            "albedo-rows", theta, lambda: _row_arrays(theta, wi, wo, w),
            "x".join(map(str, resolution or ())) or "default")
        zeros = np.zeros((flat.size, 3))
        self.nodes = _Data(_Lazy(wi.reshape(-1, 3), t_idx), _Lazy(wo.reshape(-1, 3), flat), ci,
                           co, ch, cd, zeros, zeros)
        self.theta = theta

    def _sum(self, values: np.ndarray, w: np.ndarray, starts: np.ndarray) -> np.ndarray:
        return np.add.reduceat(w.reshape(-1, *(1,) * (values.ndim - 1)) * values, starts, axis=0)

    def albedo_basis(self, prob, u: np.ndarray, deriv: bool = False):
        """alpha (T, K), alpha_o (T, 3) [, d alpha / du (T, K, S), d alpha_o / du (T, 3, S)],
        node values summed per angle in blocks of whole angles (of :data:`ROW_BLOCK` nodes or
        so): the temporaries stay small and are reused."""
        out = None
        for a, b in self._blocks():
            lo, hi = self.starts[a], (self.starts[b] if b < self.starts.size else len(self.w))
            nodes = self.nodes.slice(lo, hi)
            terms = (prob.basis(u, nodes, broadcast=False) if not deriv
                     else prob.basis_derivatives(u, nodes, broadcast=False))
            sums = [self._sum(t, self.w[lo:hi], self.starts[a:b] - lo) for t in terms]
            if out is None:
                out = [np.empty((self.starts.size, *x.shape[1:])) for x in sums]
            for o, x in zip(out, sums, strict=True):
                o[a:b] = x
        out[1] = np.broadcast_to(out[1][:, None], (out[1].shape[0], 3)) if out[1].ndim == 1 \
            else out[1]
        if deriv and out[3].ndim == 2:
            out[3] = np.broadcast_to(out[3][:, None, :], (out[3].shape[0], 3, out[3].shape[1]))
        return tuple(out)

    def _blocks(self) -> list[tuple[int, int]]:
        """[a, b) ranges of angles with about :data:`ROW_BLOCK` nodes each."""
        blocks, a = [], 0
        ends = np.append(self.starts[1:], len(self.w))
        while a < self.starts.size:
            b = int(np.searchsorted(ends, self.starts[a] + ROW_BLOCK, side="right"))
            b = min(max(b, a + 1), self.starts.size)
            blocks.append((a, b))
            a = b
        return blocks


#: Nodes per block of :meth:`_Rows.albedo_basis`.
ROW_BLOCK = 1 << 15


def _judged(n: int) -> np.ndarray:
    """Which of ``n`` albedo rows are judged for plausibility: the solver's angles within the
    dense grid (the hemispherical quadrature's last node lies beyond it), and every row added
    after them (angles of the dense grid itself)."""
    theta = _solver_rows()[0].theta
    return np.concatenate([theta <= DENSE_THETA_I[-1] + 1e-12, np.ones(n - theta.size, bool)])


@lru_cache(maxsize=1)
def _dense_rows() -> _Rows:
    """The rows of :data:`~brdf_usd.physics.DENSE_THETA_I` at the physics module's resolution,
    on which the final colours are checked (built once per process)."""
    return _Rows(DENSE_THETA_I, None)


@lru_cache(maxsize=1)
def _solver_rows() -> tuple[_Rows, _Rows]:
    """The solver's angles (the hemispherical quadrature plus both ends of the dense grid) at
    its own resolution and at the physics module's."""
    theta = np.concatenate([incidence_quadrature()[0], [DENSE_THETA_I[0], DENSE_THETA_I[-1]]])
    share_angles(theta)  # the same in every process: its quadratures go to the array cache
    return _Rows(theta, SOLVER_RESOLUTION), _Rows(theta, None)


_MEASURED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _measured_albedo(measured, theta: np.ndarray) -> np.ndarray:
    """:func:`~brdf_usd.physics.measured_albedo` at ``theta``, remembered per measured BRDF
    (a table is read-only): fitting several models or metrics to one measurement, as
    ``usdbrdf fit --model ggx --model abc`` and a library build do, looks it up once."""
    key = np.asarray(theta, np.float64).tobytes()
    try:
        known = _MEASURED.setdefault(measured, {})
    except TypeError:  # not weakly referenceable or not hashable: no memory
        known = {}
    if key not in known:
        a = measured_albedo(measured, theta)
        a.flags.writeable = False
        known[key] = a
    return known[key]


class Budget:
    """The energy constraints of one fit: the measurement's albedo, the angles, the rows."""

    def __init__(self, measured, prob):
        self.prob = prob
        theta_h, self.v_h = incidence_quadrature()
        try:
            self.measured = _measured_albedo(measured, theta_h)  # (J, 3)
        except NotImplementedError:  # samples that cannot be evaluated elsewhere: no energy
            self.measured = None
        else:
            self.H = self.v_h @ self.measured  # (3,)
            self.lo = (1.0 - ENERGY_TOLERANCE) * self.H
            self.hi = (1.0 + ENERGY_TOLERANCE) * self.H
        self.v = np.concatenate([self.v_h, [0.0, 0.0]])
        self.coarse, self.fine = _solver_rows()
        # the box of x and the model's own linear rows: A x <= c, (M0, K) and (3, M0)
        K, rows = prob.K, prob.model.linear_rows
        self.box_A = np.concatenate([np.eye(K), -np.eye(K),
                                     np.array([a for a, _ in rows], float).reshape(-1, K)])
        self.box_c = np.concatenate([prob.x_hi, -prob.x_lo,
                                     np.array([[c] * 3 for _, c in rows], float).reshape(-1, 3)]).T

    @property
    def overbright(self) -> tuple[float, int, float] | None:
        """(albedo, channel, theta_i degrees) where the measurement itself reflects more than
        it receives (above :data:`~brdf_usd.physics.ALBEDO_TOLERANCE`), else None."""
        if self.measured is None:
            return None
        j, c = np.unravel_index(np.argmax(self.measured), self.measured.shape)
        a = float(self.measured[j, c])
        theta_h, _ = incidence_quadrature()
        return (a, int(c), float(np.degrees(theta_h[j]))) if a > ALBEDO_TOLERANCE else None

    # -- the colours --------------------------------------------------------------------

    def solve(self, G, b, alpha, alpha_o, v, band=None):
        """x (K, 3) minimising ``x'Gx - 2b'x`` per channel within the box of x and plausible at
        every angle of ``alpha`` (T, K) and ``alpha_o`` (T, 3); with ``band`` = (lo, hi) (3,)
        also with its hemispherical albedo (weights ``v`` (T,) over the angles) in that band,
        moved into reach where it is not."""
        K = self.prob.K
        box_A = np.broadcast_to(self.box_A, (3, *self.box_A.shape))
        box_c = self.box_c
        judged = _judged(alpha.shape[0])
        plaus_A = np.broadcast_to(alpha[judged], (3, int(judged.sum()), K))
        plaus_c = (1.0 - alpha_o[judged]).T  # (3, T)
        h = np.broadcast_to(v @ alpha, (3, K))
        h_o = v @ alpha_o

        def attempt(lo, hi):
            if band is None:
                A = np.concatenate([box_A, plaus_A], axis=1)
                c = np.concatenate([box_c, plaus_c], axis=1)
                return constrained_lsq(G, b, A, c, box_A.shape[1])
            A = np.concatenate([box_A, np.stack([h, -h], axis=1), plaus_A], axis=1)
            c = np.concatenate([box_c, np.stack([hi, -lo], axis=1), plaus_c], axis=1)
            return constrained_lsq(G, b, A, c, box_A.shape[1] + 2)

        lo, hi = (None, None) if band is None else (band[0] - h_o, band[1] - h_o)
        x = attempt(lo, hi)
        lost = np.isnan(x).any(axis=1)
        if lost.any() and band is not None:  # out of reach: the nearest plausible energy
            A0 = np.concatenate([box_A, plaus_A], axis=1)
            c0 = np.concatenate([box_c, plaus_c], axis=1)
            e_min, e_max = _reach(h, A0, c0)
            x = np.where(lost[:, None], attempt(np.clip(lo, e_min, e_max),
                                                np.clip(hi, e_min, e_max)), x)
            lost = np.isnan(x).any(axis=1)
        if lost.any():  # no plausible colours at these scalars at all: the box alone
            x[lost] = _box_lsq(G[lost], b[lost], self.prob.x_lo.T[lost],
                               self.prob.x_hi.T[lost])
        return x.T

    # -- the scalars (penalty residuals of the refinement) ------------------------------

    def penalties(self, x: np.ndarray, u: np.ndarray):
        """Residuals (T 3,) that are 0 where the model is plausible, the albedo above
        1 - MARGIN at each of the solver's angles and channels, times PENALTY, and their
        Jacobian (T 3, 3K + S) over (x flattened as in the solver, u)."""
        prob = self.prob
        K, S = prob.K, len(u)
        alpha, alpha_o, da, dao = self.coarse.albedo_basis(prob, u, True)
        judged = _judged(alpha.shape[0])
        alpha, alpha_o, da, dao = alpha[judged], alpha_o[judged], da[judged], dao[judged]
        over = alpha @ x + alpha_o - (1.0 - MARGIN)  # (T, 3)
        T = over.shape[0]
        chan = np.arange(3)
        # d a[t, c] / d x[k, c] = alpha[t, k]; d a[t, c] / d u = sum_k da[t, k] x[k, c] + dao
        J = np.zeros((T, 3, 3 * K + S))
        for k in range(K):
            J[:, chan, k * 3 + chan] = alpha[:, k, None]
        if S:
            J[:, :, 3 * K:] = np.einsum("tks,kc->tcs", da, x) + dao
        active = (over > 0).ravel()
        r = PENALTY * np.maximum(over, 0.0).ravel()
        return r, PENALTY * J.reshape(T * 3, -1) * active[:, None]


def _reach(h: np.ndarray, A: np.ndarray, c: np.ndarray):
    """(min, max) of ``h . x`` per channel over ``A x <= c`` (h (3, K)), at the vertices."""
    K = A.shape[2]
    found_lo = np.full(h.shape[0], np.inf)
    found_hi = np.full(h.shape[0], -np.inf)
    idx = np.arange(A.shape[1])
    x, ok = _candidates(A, c, idx, K)
    val = np.einsum("ck,cnk->cn", h, x)
    found_lo = np.where(ok, val, np.inf).min(axis=1)
    found_hi = np.where(ok, val, -np.inf).max(axis=1)
    return found_lo, np.maximum(found_hi, found_lo)


def _candidates(A: np.ndarray, c: np.ndarray, rows: np.ndarray, size: int, G=None, b=None):
    """Solutions with each set of ``size`` active rows among ``rows``, and whether they satisfy
    every row of ``A x <= c``: the vertices (G None) or the KKT points of the QP."""
    C, K = A.shape[0], A.shape[2]
    norm = np.linalg.norm(A, axis=2, keepdims=True)
    norm = np.where(norm > 0, norm, 1.0)
    An, cn = A / norm, c / norm[..., 0]
    combos = list(itertools.combinations(rows.tolist(), size))
    sets = np.array(combos, np.intp).reshape(len(combos), size)
    n = len(sets)
    As = An[:, sets]  # (C, n, s, K)
    cs = cn[:, sets]  # (C, n, s)
    if G is None:  # vertices: size == K
        mat, rhs = As, cs
    else:
        scale = np.maximum(np.einsum("ckk->c", G), 1e-300)[:, None, None]
        mat = np.zeros((C, n, K + size, K + size))
        mat[:, :, :K, :K] = (G / scale + 1e-12 * np.eye(K))[:, None]
        mat[:, :, :K, K:] = np.swapaxes(As, 2, 3)
        mat[:, :, K:, :K] = As
        rhs = np.concatenate([np.broadcast_to((b / scale[..., 0])[:, None], (C, n, K)), cs],
                             axis=2)
    det = np.linalg.det(mat)
    good = np.abs(det) > 1e-12
    safe = np.where(good[..., None, None], mat, np.eye(mat.shape[-1]))
    x = np.linalg.solve(safe, rhs[..., None])[..., :K, 0]
    ok = good & np.all(np.einsum("cmk,cnk->cnm", An, x) <= cn[:, None, :] + 1e-9, axis=2)
    return x, ok


def constrained_lsq(G: np.ndarray, b: np.ndarray, A: np.ndarray, c: np.ndarray,
                    n_always: int | None = None) -> np.ndarray:
    """argmin_x x'Gx - 2b'x subject to A x <= c, per channel; G (C, K, K), b (C, K),
    A (C, M, K), c (C, M) -> x (C, K); NaN for a channel whose feasible set is empty.

    Exact for the small K of BRDF models: the optimum of a convex quadratic program is the KKT
    point of some set of at most K active rows; every such set is solved and the best feasible
    point kept. Rows past the first ``n_always`` join only once violated (a working set: the
    optimum of fewer rows that meets every row is the optimum of all).
    """
    C, M, K = A.shape
    work = list(range(M if n_always is None else n_always))
    while True:
        rows = np.array(work, np.intp)
        sub_A, sub_c = A[:, rows], c[:, rows]
        best = np.full((C, K), np.nan)
        best_f = np.full(C, np.inf)
        for size in range(min(K, len(rows)) + 1):
            x, ok = _candidates(sub_A, sub_c, np.arange(len(rows)), size, G, b)
            f = np.einsum("cnk,ckl,cnl->cn", x, G, x) - 2 * np.einsum("ck,cnk->cn", b, x)
            f = np.where(ok, f, np.inf)
            i = np.argmin(f, axis=1)
            fi = f[np.arange(C), i]
            better = fi < best_f
            best = np.where(better[:, None], x[np.arange(C), i], best)
            best_f = np.where(better, fi, best_f)
        if len(work) == M:
            return best
        viol = np.einsum("cmk,ck->cm", A, np.nan_to_num(best)) - c
        viol[:, rows] = -np.inf
        viol[~np.isfinite(best_f)] = -np.inf
        add = np.flatnonzero(np.any(viol > 1e-9 * (1.0 + np.abs(c)), axis=0))
        if add.size == 0:
            return best
        work.extend(add.tolist())
