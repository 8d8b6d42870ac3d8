"""Energy kept by construction: after the transfer, the edited table's albedo changes by the
factor by which the edited model's changes.

Per channel, with ``A_x`` the hemispherical albedo of ``x`` (``c`` measured, ``f`` fit, ``es`` the
model at the edited lobe with the fit's colours, ``T`` edited table)::

    A_T / A_c = A_es / A_f        for an edit of the lobe (roughness, exponent, B, C, ior)

so a lobe edit never brightens or darkens the material, and a plausible source under a plausible
edited model stays plausible. The ratio transfer that carries a lobe edit (``c g``, see
:mod:`brdf_usd.edit.transfer`) does not keep it by itself: where the measurement is brighter than
the fit and the edit raises the lobe there, it adds energy (gold-metallic-paint, roughness x0.5:
+52%). That surplus (or deficit) is the lobe's, so it is taken where the lobe is: the
transferred table is multiplied, reciprocally, by a factor of the half vector's angle::

    T_k = T0_k q(theta_i,k) q(theta_o,k) p(theta_h,k)

with ``ln p`` proportional to the table's energy per solid angle at each half-vector angle
(:func:`peak_factors`: of all factors that meet the energy, the one that changes ``ln T`` least
over the solid angle, so the measured detail off the lobe stays as it was; energy the ratio
falls short of is given uniformly, since raising the peak would overrule the measurement
where it is dimmer than the fit). A uniform factor
(the earlier form) shifted ``ln T`` everywhere, which against the small residual of a
well-fitted material counted as changed detail (two-layer-gold, roughness x0.5: retention
3.23). On the formats without incident slices (MERL) ``p`` meets the lobe
change's energy, ``A_T / A_c = A_es / A_f`` per channel, summed over a strided subset
of the measured samples (:func:`lobe_peak`: sums of projected-solid-angle energies over the
same samples, so the sampling's own error cancels). What a colour change adds is the
artist's and is kept: an edit of colours only is not renormalised (the colour-only pass stays
one pass), and in a mixed edit only the lobe's energy is brought back.

``q`` and ``p`` are tables of :data:`NODES` values per channel over theta in [0, 90] degrees,
interpolated linearly, held as one table of :data:`ROWS` rows (:func:`compose`,
:func:`energy_factor`), which the previews read as uniforms (``render/glsl/transfer.glsl``).
How they are found depends on how the format measures:

- Bins that spread over every incident angle (MERL): ``p`` as above, and ``q <= 1`` only
  where an incident angle would reflect more than :data:`ANGLE_TOLERANCE` above its own share
  (:func:`lobe_peak`). Holding every angle to its share lost on the real siblings
  (blue-acrylic -> white-acrylic 1.96 -> 0.84, gold-metallic-paint -> gold-metallic-paint3
  1.25 -> 0.96: where the fit's angular distribution differs from the measurement's it moves
  energy between angles), so only the excess that would make a material reflect more than
  it receives is capped; colour changes stay the artist's and the colour-only pass stays one
  pass.
- Incident slices (RGL, :attr:`~brdf_usd.measured.base.MeasuredBrdf.incident_slices`): every
  edit, colour or lobe, keeps its energy slice by slice, :func:`slice_target`::

      A_T(theta_t) = A_c A_es / A_f + (A_e - A_es)      at each slice's elevation theta_t

  with the directional albedos of the measurement and of the unscaled table through their own
  reconstruction and the models' by the verdict's quadrature
  (:func:`brdf_usd.physics.hemisphere_quadrature`), so what is balanced is what the verdict
  and a renderer integrate. ``p`` takes the change of the slices' total energy where the
  table's energy is, then :func:`balance` finds the reciprocal ``q`` that meets every slice
  (a symmetric Sinkhorn iteration on :func:`node_matrix`). The ratio that carries a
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

#: Nodes of q and of p over theta in [0, pi/2] (evenly spaced).
NODES = 24
#: Rows of an energy factor table: q at the nodes, then p at the nodes (:func:`compose`).
ROWS = 2 * NODES
#: Bounds of a factor q (a measurement with no energy at an angle gets none from the edit).
Q_MIN, Q_MAX = 1e-3, 1e3
#: The least peak factor p before its uniform remainder, and its rounds (:func:`peak_factors`).
P_MIN = 1.0 / 16.0
PEAK_ROUNDS = 6
#: How far above its own share of the edit's energy an incident angle may reflect before it is
#: capped on a format without incident slices, and the rounds of the cap (:func:`lobe_peak`).
ANGLE_TOLERANCE = 0.25
ANGLE_ROUNDS = 8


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


def half_cos(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """cos theta_h (...) of the half vector of ``wi, wo`` (..., 3); 1 where they cancel."""
    h = np.asarray(wi, np.float64) + np.asarray(wo, np.float64)
    n = np.sqrt(np.sum(h * h, axis=-1))
    return np.where(n > 0.0, h[..., 2] / np.where(n > 0.0, n, 1.0), 1.0)


def compose(q: np.ndarray | None = None, p: np.ndarray | None = None) -> np.ndarray:
    """The energy factor table (ROWS, 3): ``q`` (NODES, 3) over theta_i and theta_o, then ``p``
    (NODES, 3) over theta_h; ones where None."""
    out = np.ones((ROWS, 3))
    if q is not None:
        out[:NODES] = q
    if p is not None:
        out[NODES:] = p
    return out


def energy_factor(k: np.ndarray, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """``q(theta_i) q(theta_o) p(theta_h)`` (..., 3) of a factor table ``k`` (:func:`compose`)
    at directions ``wi, wo`` (..., 3): the factor of the renormalisation, as the previews
    apply it (render/glsl/transfer.glsl)."""
    wi = np.asarray(wi, np.float64)
    wo = np.asarray(wo, np.float64)
    shape = np.broadcast_shapes(wi.shape, wo.shape)[:-1]
    wi = np.broadcast_to(wi, (*shape, 3)).reshape(-1, 3)
    wo = np.broadcast_to(wo, (*shape, 3)).reshape(-1, 3)
    k = np.asarray(k, np.float64)
    q, p = k[:NODES], k[NODES:]
    out = (interpolate(q, *hat_position(wi[:, 2])) * interpolate(q, *hat_position(wo[:, 2]))
           * interpolate(p, *hat_position(half_cos(wi, wo))))
    return out.T.reshape(*shape, 3)


def node_energies(x: np.ndarray, cos_h: np.ndarray) -> np.ndarray:
    """(NODES, ...) : ``x`` (n, ...) summed onto the nodes of theta_h (hat weights of
    ``cos_h`` (n,))."""
    j, t = hat_position(cos_h)
    x = np.asarray(x, np.float64)
    flat = x.reshape(len(j), -1)
    out = np.empty((NODES, flat.shape[1]))
    for c in range(flat.shape[1]):
        out[:, c] = (np.bincount(j, flat[:, c] * (1.0 - t), NODES)
                     + np.bincount(j + 1, flat[:, c] * t, NODES))
    return out.reshape(NODES, *x.shape[1:])


def peak_factors(energy: np.ndarray, weights: np.ndarray, cos_h: np.ndarray,
                 target: np.ndarray) -> np.ndarray:
    """p (NODES, 3) over theta_h with which ``sum_k energy_k p(theta_h,k) = target`` per
    channel: ``energy`` (n, 3) the samples' energies, ``weights`` (n,) their solid angles,
    ``cos_h`` (n,) their half vectors.

    Energy above the target is taken where the table's energy is: of all factors that meet
    it, ``ln p`` proportional to the table's energy per solid angle at each half-vector angle,
    ``r_n = E_n / W_n`` (scaled to a largest value of 1), is the one that changes ``ln T`` the
    least over the solid angle (to first order: the Lagrange condition of
    ``min sum_n W_n (ln p_n)^2`` with ``sum_n E_n p_n`` fixed), so the measured detail off the
    lobe stays as it is. Each round multiplies ``p`` by ``exp(mu r_n)`` of the energies as
    scaled so far, ``mu`` in ``[-1, 0]``: ``mu >= -1`` keeps ``r exp(mu r)`` increasing in
    ``r``, so a brighter angle never ends darker than a dimmer one (no dark ring in a
    highlight), and so does every composition of such rounds. After :data:`PEAK_ROUNDS`
    rounds ``p`` is bounded below by :data:`P_MIN` and what is left is taken uniformly, so the
    target is met exactly.

    Energy below the target is given uniformly: the ratio falls short where the measurement
    is dimmer than the fit under the edited lobe, and raising the peak there would overrule
    the measurement (blue-metallic-paint -> blue-metallic-paint2, ABC: 0.63 -> 0.20 when the
    peak was raised). Channels with no energy or no target get 1.
    """
    e_n = node_energies(energy, cos_h)
    w_n = node_energies(weights, cos_h)
    w_n = np.maximum(w_n, 1e-12 * max(float(w_n.max()), 1e-300))
    target = np.asarray(target, np.float64)
    p = np.ones((NODES, 3))
    for ch in range(3):
        e0, want = e_n[:, ch], float(target[ch])
        if not (float(e0.sum()) > 0.0 and math.isfinite(want) and want > 0.0):
            continue
        pc = np.ones(NODES)
        for _ in range(PEAK_ROUNDS):
            e = e0 * pc
            if float(e.sum()) <= want * (1.0 + 1e-9):
                break
            r = e / w_n
            r = r / r.max()
            lo, hi = -1.0, 0.0
            for _ in range(50):  # bisection: sum_n e_n exp(mu r_n) is increasing in mu
                mu = 0.5 * (lo + hi)
                if float(np.dot(e, np.exp(mu * r))) < want:
                    lo = mu
                else:
                    hi = mu
            pc = pc * np.exp(0.5 * (lo + hi) * r)
        pc = np.maximum(pc, P_MIN)
        p[:, ch] = pc * (want / float(np.dot(e0, pc)))  # exact, uniform past the bound
    return np.clip(p, Q_MIN, Q_MAX)


def lobe_peak(wi, wo, weights, s, valid, c, f, es, eps_rho) -> np.ndarray:
    """The factor table (ROWS, 3) that gives the transfer of the edit's lobe change alone the
    model's energy change, ``A_T / A_c = A_es / A_f`` per channel, on samples with directions
    ``wi, wo`` (n, 3), weights (n,), factors ``s``, validity, measured ``c``, fitted ``f`` and
    shape-edited ``es`` (3, n): ``p`` by :func:`peak_factors`, and ``q <= 1`` where an incident
    angle would reflect more than :data:`ANGLE_TOLERANCE` above its own share,
    ``A_T(theta) <= (1 + tol) A_c(theta) A_es(theta) / A_f(theta)``.

    The lobe change alone is carried by the ratio (``w = 1``, :mod:`brdf_usd.edit.transfer`), so
    ``T_shape = c (es + eps) / (f + eps)``. Every albedo is a sum of projected-solid-angle
    energies over the same samples, so the sampling's own error cancels: where the measurement
    equals the fit, the factors are 1 (to the order of eps) however coarse the sampling.

    The ratio moves energy between incident angles as the measurement's residual does, and
    real siblings confirm it: holding every angle to its share lost them (gold-metallic-paint
    -> gold-metallic-paint3 1.25 -> 0.96, GGX). But a residual that is large where the edited
    lobe gains most, a measurement's noisy grazing samples under a widened lobe, would make
    an angle reflect more than it receives (chm_orange on the MERL grid, roughness x1.8:
    albedo 1.88 at 80 degrees for a share of 0.72): that excess is capped, and ``p`` then
    meets the total. Incident energies count both orders of each pair, half each (the table
    is reciprocal, the factor too).
    """
    from .transfer import RATIO, transfer

    eps = np.asarray(s) * np.asarray(eps_rho, np.float64)[:, None]
    t = transfer(RATIO, c, f, es, eps)
    with np.errstate(invalid="ignore", divide="ignore"):
        ws = np.where(valid & (s > 0), np.asarray(weights)[None, :] / s, 0.0)

    def each(x):
        with np.errstate(invalid="ignore"):
            e = np.where(ws > 0, ws * x, 0.0)
        return np.where(np.isfinite(e), e, 0.0)

    ec, ef, ees, x = (each(v) for v in (c, f, es, t))
    ac, af, aes = ec.sum(axis=1), ef.sum(axis=1), ees.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        target = ac * aes / af
    target = np.where((ac > 0) & (af > 0) & np.isfinite(target), target, np.nan)
    weights = np.asarray(weights, np.float64)
    cos_h = half_cos(wi, wo)
    hi, ho, hh = hat_position(wi[:, 2]), hat_position(wo[:, 2]), hat_position(cos_h)
    both = np.concatenate([wi[:, 2], wo[:, 2]])

    def by_angle(y):  # (NODES, 3): the energy at each incident angle, both orders half each
        return node_energies(0.5 * np.concatenate([y, y], axis=1).T, both)

    bc, bf = by_angle(ec), by_angle(ef)
    with np.errstate(invalid="ignore", divide="ignore"):
        cap = (1.0 + ANGLE_TOLERANCE) * bc * by_angle(ees) / bf
    ok = np.isfinite(cap) & (bf > 0) & (bc > 1e-4 * bc.max(axis=0))
    q = np.ones((NODES, 3))
    for _ in range(ANGLE_ROUNDS):
        y = x * interpolate(q, *hi) * interpolate(q, *ho)
        p = peak_factors(y.T, weights, cos_h, target)
        have = by_angle(y * interpolate(p, *hh))
        r = np.where(ok & (have > 0), cap / np.where(have > 0, have, 1.0), 1.0)
        if r.min() >= 1.0 - 1e-3:
            break
        q = np.clip(q * np.sqrt(np.minimum(r, 1.0)), P_MIN, 1.0)
    return compose(q, p)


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
    """The reciprocal scaling ``T q(theta_i) q(theta_o) p(theta_h)`` over one measured sampling
    (the samples' hat positions cached).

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
        self.jh, self.th = hat_position(half_cos(wi, wo))
        self.valid = np.ascontiguousarray(valid, bool)
        self.kernels = bool(kernels)
        self.parallel = bool(parallel)

    def scale(self, t0: np.ndarray, k: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``t0 q(theta_i) q(theta_o) p(theta_h)`` of a factor table ``k`` (:func:`compose`)
        where measured and positive, ``t0`` elsewhere (noise below zero keeps its value; into
        ``out``, which may be ``t0``; a new array when None)."""
        if self.kernels:
            from ._energy_kernels import scale

            dst = np.empty_like(t0) if out is None else out
            return scale(self.ji, self.ti, self.jo, self.to, self.jh, self.th, k, self.valid,
                         t0, dst, self.parallel)
        q, p = k[:NODES], k[NODES:]
        k = (interpolate(q, self.ji, self.ti) * interpolate(q, self.jo, self.to)
             * interpolate(p, self.jh, self.th))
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
    "ANGLE_ROUNDS",
    "ANGLE_TOLERANCE",
    "BALANCE_ITERATIONS",
    "BALANCE_TOLERANCE",
    "NODES",
    "PEAK_ROUNDS",
    "P_MIN",
    "Q_MAX",
    "Q_MIN",
    "ROWS",
    "Renormaliser",
    "balance",
    "compose",
    "energy_factor",
    "half_cos",
    "hat_position",
    "interpolate",
    "lobe_peak",
    "node_energies",
    "node_matrix",
    "peak_factors",
    "slice_target",
]
