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
transfer.glsl``). How it is found depends on how the format measures:

- Bins that spread over every incident angle (MERL): every node holds the same value, the
  lobe's deviation above, from sums over a strided subset of the samples. A factor per
  incident angle was measured there too and lost on the real siblings (blue-acrylic ->
  white-acrylic 1.96 -> 0.84: where the fit's angular distribution differs from the
  measurement's it moves energy between angles), so colour changes stay the artist's and the
  colour-only pass stays one pass.
- Incident slices (RGL, :attr:`~brdf_usd.measured.base.MeasuredBrdf.incident_slices`): every
  edit, colour or lobe, keeps its energy slice by slice, :func:`slice_target`::

      A_T(theta_t) = A_c A_es / A_f + (A_e - A_es)      at each slice's elevation theta_t

  with the directional albedos of the measurement and of the unscaled table through their own
  reconstruction and the models' by the verdict's quadrature
  (:func:`brdf_usd.physics.hemisphere_quadrature`), so what is balanced is what the verdict
  and a renderer integrate. :func:`balance` finds the reciprocal ``q`` that meets every
  slice (a symmetric Sinkhorn iteration on :func:`node_matrix`). The ratio that carries a
  lobe edit moves energy between incident angles where the measured peak leaves the mirror
  direction at oblique incidence (chm_orange, roughness 0.088 -> 0.045: 0.92 of the intended
  energy at normal incidence, 0.53 at 30 degrees; chm_mint, roughness x1.5: 2.5x at 81
  degrees), which one factor per channel cannot undo. A re-placed file's slices (every 5
  degrees, :func:`brdf_usd.measured.rgl.writer.replacement_grid`) hold it between the source's.

A zero edit is never renormalised (the editor returns the source).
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


#: Iterations (at most) of the per-slice balance (:func:`balance`) and the
#: largest ``|ln(target / energy)|`` of a slice at which it stops.
BALANCE_ITERATIONS = 60
BALANCE_TOLERANCE = 1e-4


def node_matrix(rho: np.ndarray, w: np.ndarray, cos_o: np.ndarray) -> np.ndarray:
    """M (3, n, NODES): the energy ``sum_m w rho`` of each incident angle (rows of ``rho``
    (n, m, 3), quadrature weights ``w`` (n, m) with cos_o in them) that rides on each node of
    ``q(theta_o)`` (the hat weights of ``cos_o`` (n, m)); negative values count as 0."""
    n = rho.shape[0]
    j, t = hat_position(np.asarray(cos_o).reshape(-1))
    row = np.repeat(np.arange(n), rho.shape[1]) * NODES
    e = (np.clip(np.nan_to_num(np.asarray(rho, np.float64)), 0.0, None)
         * np.asarray(w)[..., None]).reshape(-1, 3)
    m = np.empty((3, n * NODES))
    for ch in range(3):
        m[ch] = (np.bincount(row + j, e[:, ch] * (1.0 - t), n * NODES)
                 + np.bincount(row + j + 1, e[:, ch] * t, n * NODES))
    return m.reshape(3, n, NODES)


def slice_target(ac: np.ndarray, af: np.ndarray, ae: np.ndarray,
                 aes: np.ndarray) -> np.ndarray:
    """The edited table's energy per slice and channel: ``A_c A_es / A_f + (A_e - A_es)``.

    The lobe change (``es``, the model at the edited lobe with the fit's colours) scales the
    measurement's energy as it scales the model's, ``A_T / A_c = A_es / A_f``; the colour
    change adds what it adds to the model, ``A_e - A_es``, so that the energy the fit does
    not explain is neither multiplied by a colour edit nor taken away by it. A lobe-only edit
    gives ``A_c A_e / A_f``, a colour-only one ``A_c + (A_e - A_f)``, no edit ``A_c``.
    Slices with no measured or fitted energy keep the transfer's (NaN here).
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        t = ac * aes / af + (ae - aes)
    return np.where((ac > 0) & (af > 0) & np.isfinite(t), t, np.nan)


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


def balance(m: np.ndarray, target: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """q (NODES, 3) with which each incident angle ``theta`` (n,) of a table reflects
    ``target`` (n, 3; NaN: no constraint) once scaled by ``q(theta_i) q(theta_o)``; ``m``
    its :func:`node_matrix`, ``E_t = q(theta_t) sum_n m[t, n] q_n``.

    A symmetric (Sinkhorn) balance: each step multiplies ``q`` by the square root of the
    angles' ``target / E``, interpolated over the nodes along theta (flat beyond the outer
    angles); the factor stays reciprocal and the energy is exact angle by angle.
    """
    theta = np.asarray(theta, np.float64)
    js, ts = hat_position(np.cos(theta))
    nodes = np.linspace(0.0, 0.5 * math.pi, NODES)
    target = np.asarray(target, np.float64)
    q = np.ones((NODES, 3))
    for _ in range(BALANCE_ITERATIONS):
        qi = interpolate(q, js, ts).T  # q(theta_t) (n, 3)
        e = qi * np.einsum("ctn,nc->tc", m, q)
        ok = (e > 0) & np.isfinite(target) & (target > 0)
        lr = np.log(np.where(ok, target, 1.0) / np.where(ok, e, 1.0))
        if not ok.any() or np.max(np.abs(lr[ok])) < BALANCE_TOLERANCE:
            break
        for ch in range(3):
            k = ok[:, ch]
            if k.any():
                q[:, ch] *= np.exp(0.5 * np.interp(nodes, theta[k], lr[k, ch]))
        q = np.clip(q, Q_MIN, Q_MAX)
    return np.ascontiguousarray(q)


__all__ = [
    "BALANCE_ITERATIONS",
    "BALANCE_TOLERANCE",
    "NODES",
    "Q_MAX",
    "Q_MIN",
    "Renormaliser",
    "balance",
    "energy_factor",
    "factors",
    "hat_position",
    "interpolate",
    "lobe_deviation",
    "node_matrix",
    "slice_target",
]
