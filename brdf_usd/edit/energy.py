"""Energy kept by construction: after the transfer, the edited table's albedo changes by the
factor by which the edited model's changes.

Per channel, with ``A_x`` the hemispherical albedo of ``x`` (``c`` measured, ``f`` fit, ``es`` the
model at the edited lobe with the fit's colours, ``T`` edited table)::

    A_T / A_c = A_es / A_f        for an edit of the lobe (roughness, exponent, B, C, ior)

so a lobe edit never brightens or darkens the material, and a plausible source under a plausible
edited model stays plausible. The ratio transfer that carries a lobe edit (``c g``, see
:mod:`brdf_usd.edit.transfer`) does not keep it by itself: where the measurement is brighter than
the fit and the edit raises the lobe there, it adds energy (gold-metallic-paint, roughness x0.5:
+52%). The deviation ``D = (A_{c g_s} / A_c) / (A_es / A_f)`` of the lobe change alone is
measured on a strided subset of the measured samples (:func:`lobe_deviation`: sums of
projected-solid-angle energies over the same samples, so the sampling's own error cancels), and
the transferred table is divided by it, reciprocally::

    T_k = T0_k q(theta_i,k) q(theta_o,k),     q = 1 / sqrt(D)

(``T(wi, wo) = T(wo, wi)`` wherever ``T0`` is reciprocal). What a colour change adds is the
artist's and is kept: an edit of colours only is not renormalised (``q = 1``, and the colour-only
pass stays one pass), and in a mixed edit only the lobe's deviation is removed.

``q`` is a table of :data:`NODES` values per channel over theta in [0, 90] degrees, interpolated
linearly (:func:`energy_factor`), which the previews read as uniforms (``render/glsl/
transfer.glsl``). Today every node holds the same value: a factor per incident angle (matching
``A_T(theta) / A_c(theta) = A_e(theta) / A_f(theta)`` angle by angle, by a symmetric Sinkhorn
iteration on a node matrix of the table's energies) was measured too and lost: where the fit's
angular distribution differs from the measurement's it moves energy between angles against the real
siblings (blue-acrylic -> white-acrylic 1.96 -> 0.84), it distorts more of the measured detail
(silver-paint roughness x0.5: retention 1.50 against 1.37), and RGL files, measured on a few
incident angles, leave most nodes without samples (docs/edit_transfers.md).

A zero edit is never renormalised (the editor returns the source), and neither is a format
whose sample weights do not integrate an edited lobe (``MeasuredBrdf.integrating_weights``
False: RGL, whose samples follow the source's lobe; the estimate of ``D`` was off by 2x there).
"""

from __future__ import annotations

import math

import numpy as np

#: Nodes of q over theta in [0, pi/2] (evenly spaced).
NODES = 24
#: Bounds of a factor q (a measurement with no energy at an angle gets none from the edit).
Q_MIN, Q_MAX = 1e-3, 1e3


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


def lobe_deviation(weights, s, valid, c, f, es, eps_rho) -> np.ndarray:
    """D (3,): how far the transfer of the edit's lobe change alone departs from the model's
    energy change, ``(A_T_shape / A_c) / (A_es / A_f)`` per channel, on samples with weights
    (n,), factors ``s``, validity, measured ``c``, fitted ``f`` and shape-edited ``es`` (3, n);
    1 where a channel has no energy.

    The lobe change alone is carried by the ratio (``w = 1``, :mod:`brdf_usd.edit.transfer`), so
    ``T_shape = c (es + eps) / (f + eps)``. Every albedo is a sum of projected-solid-angle
    energies over the same samples, so the sampling's own error cancels: where the measurement
    equals the fit, ``D = 1`` (to the order of eps) however coarse the sampling.
    """
    from .transfer import RATIO, transfer

    eps = np.asarray(s) * np.asarray(eps_rho, np.float64)[:, None]
    t = transfer(RATIO, c, f, es, eps)
    with np.errstate(invalid="ignore", divide="ignore"):
        ws = np.where(valid & (s > 0), np.asarray(weights)[None, :] / s, 0.0)

        def total(x):
            e = np.where(ws > 0, ws * x, 0.0)
            return np.where(np.isfinite(e), e, 0.0).sum(axis=1)

        ac, af = total(c), total(f)
        d = (total(t) / ac) / (total(es) / af)
    return np.where(np.isfinite(d) & (d > 0) & (ac > 0) & (af > 0), d, 1.0)


def factors(deviation: np.ndarray) -> np.ndarray:
    """q (NODES, 3) that undo a deviation D (3,): ``q(theta_i) q(theta_o) = 1 / D``, the same
    at every angle, bounded to [Q_MIN, Q_MAX]."""
    q = np.clip(1.0 / np.sqrt(np.asarray(deviation, np.float64)), Q_MIN, Q_MAX)
    return np.ascontiguousarray(np.broadcast_to(q, (NODES, 3)))


class Renormaliser:
    """The reciprocal scaling ``T q(theta_i) q(theta_o)`` over one measured sampling (the
    samples' hat positions cached).

    Parameters
    ----------
    wi, wo : (N, 3) sample directions.
    valid : (3, N) measured coefficients.
    kernels : use the numba pass (default); ``False``: the numpy reference.
    parallel : the numba pass on all cores.
    """

    def __init__(self, wi, wo, valid, kernels: bool = True, parallel: bool = True):
        self.ji, self.ti = hat_position(np.asarray(wi)[:, 2])
        self.jo, self.to = hat_position(np.asarray(wo)[:, 2])
        self.valid = np.ascontiguousarray(valid, bool)
        self.kernels = bool(kernels)
        self.parallel = bool(parallel)

    def scale(self, t0: np.ndarray, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``t0 q(theta_i) q(theta_o)`` where measured and positive, ``t0`` elsewhere (noise below
        zero keeps its value; into ``out``, which may be ``t0``; a new array when None)."""
        if self.kernels:
            from ._energy_kernels import scale

            dst = np.empty_like(t0) if out is None else out
            return scale(self.ji, self.ti, self.jo, self.to, q, self.valid, t0, dst,
                         self.parallel)
        k = interpolate(q, self.ji, self.ti) * interpolate(q, self.jo, self.to)
        res = np.where(self.valid & (t0 > 0), t0 * k, t0)
        if out is not None:
            out[...] = res
            return out
        return res


__all__ = [
    "NODES",
    "Q_MAX",
    "Q_MIN",
    "Renormaliser",
    "energy_factor",
    "factors",
    "hat_position",
    "interpolate",
    "lobe_deviation",
]
