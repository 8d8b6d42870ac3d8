"""Energy kept by construction: after the transfer, the edited table's directional albedo changes
by the factor by which the edited model's changes.

Per incident angle ``theta`` and channel, with ``A_x(theta)`` the directional albedo of ``x``
(``c`` measured, ``f`` fit, ``e`` edited model, ``T`` edited table)::

    A_T(theta) / A_c(theta) = A_e(theta) / A_f(theta)

so an edit never brightens or darkens what the artist did not touch, and a plausible source
under a plausible edited model stays plausible. The transferred table ``T0`` is renormalised
reciprocally, each coefficient by the product of one factor per direction::

    T_k = T0_k q(theta_i,k) q(theta_o,k)

(so ``T(wi, wo) = T(wo, wi)`` wherever ``T0`` is reciprocal). ``q`` is piecewise linear in
``theta`` on :data:`NODES` nodes over [0, 90] degrees, per channel. The albedos are sums over the
measured samples, each sample's projected-solid-angle energy ``W_k T_k / s_k`` shared between the
two nodes around its ``theta_i`` (the hat functions of the interpolation); the model's ratio
``A_e / A_f`` comes from :func:`brdf_usd.physics.model_albedo` at the nodes (the model itself, not
its samples on a coarse table). The factors solve ``q_b (M q)_b = A_c(b) A_e(b) / A_f(b)``, with
``M[b, b'] = sum_k hat_b(theta_i) hat_b'(theta_o) W_k T0_k / s_k``, by the symmetric Sinkhorn
iteration ``q <- sqrt(q A* / (M q))`` (:data:`ITERATIONS` steps on a NODES x NODES matrix: no
pass over the table). Nodes without measured energy keep ``q = 1``; ``q`` is bounded to
[:data:`Q_MIN`, :data:`Q_MAX`].

A zero edit gives ``q = 1`` exactly (it is never computed: the editor returns the source).
The previews apply the same ``q`` (a small table of NODES x 3 uniforms, ``render/glsl/edit.glsl``).
"""

from __future__ import annotations

import math

import numpy as np

#: Nodes of q over theta in [0, pi/2] (evenly spaced).
NODES = 24
#: Sinkhorn steps on the node matrix.
ITERATIONS = 30
#: Bounds of a factor q (a measurement with no energy at an angle gets none from the edit).
Q_MIN, Q_MAX = 1e-3, 1e3


def node_theta() -> np.ndarray:
    """The nodes (NODES,) in radians."""
    return np.linspace(0.0, 0.5 * math.pi, NODES)


def hat_position(cos_theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(j (int32), t (float64)): the node below ``theta = arccos(cos_theta)`` and the fraction
    towards the next one (theta clipped to [0, pi/2])."""
    theta = np.arccos(np.clip(np.asarray(cos_theta, np.float64), 0.0, 1.0))
    x = theta * ((NODES - 1) / (0.5 * math.pi))
    j = np.clip(np.floor(x), 0, NODES - 2).astype(np.int32)
    return j, x - j


def interpolate(q: np.ndarray, j: np.ndarray, t: np.ndarray) -> np.ndarray:
    """q (NODES, 3) at hat positions (j, t) (n,): (3, n)."""
    return (q[j] * (1.0 - t)[:, None] + q[j + 1] * t[:, None]).T


def energy_factor(q: np.ndarray, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """``q(theta_i) q(theta_o)`` (..., 3) at directions ``wi, wo`` (..., 3): the factor of the
    renormalisation, as the previews apply it (render/glsl/edit.glsl)."""
    wi = np.asarray(wi, np.float64)
    wo = np.asarray(wo, np.float64)
    shape = np.broadcast_shapes(wi.shape, wo.shape)[:-1]
    ji, ti = hat_position(np.broadcast_to(wi[..., 2], shape).reshape(-1))
    jo, to = hat_position(np.broadcast_to(wo[..., 2], shape).reshape(-1))
    q = np.asarray(q, np.float64)
    k = interpolate(q, ji, ti) * interpolate(q, jo, to)
    return k.T.reshape(*shape, 3)


def solve(matrix: np.ndarray, target: np.ndarray, iterations: int = ITERATIONS) -> np.ndarray:
    """q (NODES, 3) with ``q_b (M q)_b = target_b`` per channel (module docstring); 1 where a
    node has no energy in the table or in the target."""
    m = np.asarray(matrix, np.float64)  # (NODES, NODES, 3)
    a = np.asarray(target, np.float64)  # (NODES, 3)
    live = (m.sum(axis=1) > 0) & (a > 0) & np.isfinite(a)
    q = np.ones_like(a)
    for _ in range(iterations):
        mq = np.einsum("abc,bc->ac", m, q)
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.sqrt(q * a / mq)
        q = np.where(live & np.isfinite(step) & (step > 0), np.clip(step, Q_MIN, Q_MAX), q)
    return q


def model_albedo_nodes(model, params) -> np.ndarray:
    """The model's directional albedo (NODES, 3) at the nodes
    (:func:`brdf_usd.physics.model_albedo`)."""
    from ..physics import model_albedo

    return np.asarray(model_albedo(model, params, node_theta()), np.float64)


def ratio_of(edited: np.ndarray, fitted: np.ndarray) -> np.ndarray:
    """A_e / A_f (NODES, 3); 1 where the fit reflects nothing."""
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.asarray(edited, np.float64) / np.asarray(fitted, np.float64)
    return np.where(np.isfinite(r) & (fitted > 0), r, 1.0)


def model_ratio(model, fit_params, edited_params) -> np.ndarray:
    """A_e / A_f (NODES, 3) of the model at the nodes (1 where the fit reflects nothing)."""
    return ratio_of(model_albedo_nodes(model, edited_params), model_albedo_nodes(model, fit_params))


def lobe_deviation(wi, wo, weights, s, valid, c, f, es, eps_rho) -> np.ndarray:
    """D (NODES, 3): how far the transfer of the edit's lobe change alone departs from the
    model's energy change, ``(A_T_shape / A_c) / (A_es / A_f)`` per node, on samples ``wi, wo``
    (n, 3) with weights (n,), factors ``s``, validity, measured ``c``, fitted ``f`` and
    shape-edited ``es`` (3, n); 1 where a node has no energy.

    The lobe change alone is carried by the ratio (``w = 1``, :mod:`brdf_usd.edit.transfer`), so
    ``T_shape = c (es + eps) / (f + eps)``. Every albedo is a sum over the same samples, so the
    sampling's own error cancels: where the measurement equals the fit, ``D = 1`` (to the order
    of eps) however coarse the sampling.
    """
    from .transfer import RATIO, transfer

    eps = np.asarray(s) * np.asarray(eps_rho, np.float64)[:, None]
    t = transfer(RATIO, c, f, es, eps)
    ji, ti = hat_position(np.asarray(wi)[:, 2])
    with np.errstate(invalid="ignore", divide="ignore"):
        ws = np.where(valid & (s > 0), np.asarray(weights)[None, :] / s, 0.0)

    def node_sums(x):
        e = np.where(ws > 0, ws * x, 0.0)
        e = np.where(np.isfinite(e), e, 0.0)
        return np.stack([np.bincount(ji, e[ch] * (1.0 - ti), NODES)
                         + np.bincount(ji + 1, e[ch] * ti, NODES) for ch in range(3)], axis=1)

    ac, af = node_sums(c), node_sums(f)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = (node_sums(t) / ac) / (node_sums(es) / af)
    return np.where(np.isfinite(d) & (d > 0) & (ac > 0) & (af > 0), d, 1.0)


class Renormaliser:
    """The energy renormalisation of one measured sampling (the samples' hat positions cached),
    applied to transferred tables of it.

    Parameters
    ----------
    wi, wo : (N, 3) sample directions.
    weights : (N,) projected-solid-angle weights ``W_k``.
    s : (3, 1) per-channel or (3, N) per-sample factors.
    valid : (3, N) measured coefficients.
    c : (3, N) the measured coefficients.
    kernels : use the numba passes (default); ``False``: the numpy reference.
    parallel : the numba passes on all cores.
    """

    def __init__(self, wi, wo, weights, s, valid, c, kernels: bool = True,
                 parallel: bool = True):
        self.ji, self.ti = hat_position(np.asarray(wi)[:, 2])
        self.jo, self.to = hat_position(np.asarray(wo)[:, 2])
        self.w = np.ascontiguousarray(weights, np.float64)
        self.s = np.ascontiguousarray(s, np.float64)
        self.valid = np.ascontiguousarray(valid, bool)
        self.kernels = bool(kernels)
        self.parallel = bool(parallel)
        #: A_c (NODES, 3): the measurement's albedo at the nodes.
        self.albedo_c = self.matrix(np.ascontiguousarray(c, np.float64)).sum(axis=1)

    def matrix(self, x: np.ndarray) -> np.ndarray:
        """M (NODES, NODES, 3): sum_k hat_b(theta_i) hat_b'(theta_o) W_k x_k / s_k over the
        measured samples (its row sums are the albedo at the nodes: the hats sum to 1)."""
        if self.kernels:
            from ._energy_kernels import matrix

            return matrix(self.ji, self.ti, self.jo, self.to, self.w, self.s, self.valid,
                          np.ascontiguousarray(x, np.float64), NODES, self.parallel)
        s = np.broadcast_to(self.s, x.shape)
        with np.errstate(invalid="ignore", divide="ignore"):
            e = np.where(self.valid & (s > 0), self.w[None, :] * x / s, 0.0)
        e = np.where(np.isfinite(e), e, 0.0)
        out = np.zeros((NODES * NODES, 3))
        for di, wi_ in ((0, 1.0 - self.ti), (1, self.ti)):
            for do, wo_ in ((0, 1.0 - self.to), (1, self.to)):
                idx = (self.ji + di) * NODES + (self.jo + do)
                for ch in range(3):
                    out[:, ch] += np.bincount(idx, e[ch] * (wi_ * wo_), NODES * NODES)
        return out.reshape(NODES, NODES, 3)

    def factors(self, t0: np.ndarray, ratio: np.ndarray) -> np.ndarray:
        """q (NODES, 3) for the transferred table ``t0`` (3, N) and the model's ratio
        ``A_e / A_f`` (NODES, 3)."""
        return solve(self.matrix(t0), self.albedo_c * ratio)

    def scale(self, t0: np.ndarray, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``t0 q(theta_i) q(theta_o)`` where measured, ``t0`` elsewhere (into ``out``, which may
        be ``t0``; a new array when None)."""
        if self.kernels:
            from ._energy_kernels import scale

            dst = np.empty_like(t0) if out is None else out
            return scale(self.ji, self.ti, self.jo, self.to, q, self.valid, t0, dst,
                         self.parallel)
        k = interpolate(q, self.ji, self.ti) * interpolate(q, self.jo, self.to)
        res = np.where(self.valid, t0 * k, t0)
        if out is not None:
            out[...] = res
            return out
        return res


__all__ = [
    "ITERATIONS",
    "NODES",
    "Q_MAX",
    "Q_MIN",
    "Renormaliser",
    "energy_factor",
    "hat_position",
    "interpolate",
    "lobe_deviation",
    "model_albedo_nodes",
    "model_ratio",
    "node_theta",
    "ratio_of",
    "solve",
]
