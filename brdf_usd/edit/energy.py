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
of the measured samples (:class:`LobeEnergy`: sums of projected-solid-angle energies over the
same samples, so the sampling's own error cancels). What a colour change adds is the
artist's and is kept: an edit of colours only is not renormalised (the colour-only pass stays
one pass), and in a mixed edit only the lobe's energy is brought back.

``q`` and ``p`` are tables of :data:`NODES` values per channel over theta in [0, 90] degrees,
interpolated linearly, held as one table of :data:`ROWS` rows (:func:`compose`,
:func:`energy_factor`), which the previews read as uniforms (``render/glsl/transfer.glsl``).
How they are found depends on how the format measures:

- Bins that spread over every incident angle (MERL): ``p`` as above, and ``q <= 1`` only
  where an incident angle would reflect more than :data:`ANGLE_TOLERANCE` above its own share
  (:class:`LobeEnergy`). Holding every angle to its share lost on the real siblings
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
#: capped on a format without incident slices, and the rounds of the cap (:class:`LobeEnergy`).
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
    h = np.add(np.asarray(wi, np.float64), np.asarray(wo, np.float64))
    n2 = np.einsum("...i,...i->...", h, h)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = h[..., 2] / np.sqrt(n2)
    return np.where(n2 > 0.0, c, 1.0)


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


def node_energies(x: np.ndarray, cos_h: np.ndarray | tuple) -> np.ndarray:
    """(NODES, ...) : ``x`` (n, ...) summed onto the nodes of theta (hat weights of ``cos_h``
    (n,), or its :func:`hat_position` already computed)."""
    j, t = cos_h if isinstance(cos_h, tuple) else hat_position(cos_h)
    x = np.asarray(x, np.float64)
    flat = x.reshape(len(j), -1)
    out = np.empty((NODES, flat.shape[1]))
    for c in range(flat.shape[1]):
        out[:, c] = (np.bincount(j, flat[:, c] * (1.0 - t), NODES)
                     + np.bincount(j + 1, flat[:, c] * t, NODES))
    return out.reshape(NODES, *x.shape[1:])


def sample_nodes(wi: np.ndarray, wo: np.ndarray) -> tuple:
    """The hat positions (:func:`hat_position`) of theta_i, theta_o and theta_h of sample
    pairs (n, 3): what :func:`node_tensor` and :class:`LobeEnergy` read, computed once per
    sampling."""
    return (hat_position(np.asarray(wi)[:, 2]), hat_position(np.asarray(wo)[:, 2]),
            hat_position(half_cos(wi, wo)))


def node_tensor(x: np.ndarray, nodes: tuple, kernels: bool = False) -> np.ndarray:
    """H (3, NODES, NODES, NODES): the energies ``x`` (3, n) on the nodes of (theta_i,
    theta_o, theta_h) by their hat weights (``nodes``: :func:`sample_nodes`), so that
    ``sum_k x_k q(theta_i,k) q(theta_o,k) p(theta_h,k) = sum_abc H[a, b, c] q_a q_b p_c``
    exactly (the factor is multilinear in the hat weights): every energy of a factor table is
    then a contraction of ``H``. ``kernels``: the numba pass (the same sums, one pass)."""
    (ji, ti), (jo, to), (jh, th) = nodes
    x = np.asarray(x, np.float64)
    if kernels:
        from ._energy_kernels import node_sums

        out = np.zeros((3, NODES, NODES, NODES))
        node_sums(ji, ti, jo, to, jh, th, np.ascontiguousarray(x), out)
        return out
    n3 = NODES ** 3
    out = np.zeros(3 * n3)
    chan = (np.arange(3) * n3)[:, None]
    for wi_, di in ((1.0 - ti, 0), (ti, 1)):
        for wo_, do in ((1.0 - to, 0), (to, 1)):
            wio = wi_ * wo_
            base = ((ji + di) * NODES + (jo + do)) * NODES
            for wh_, dh in ((1.0 - th, 0), (th, 1)):
                idx = (chan + (base + jh + dh)[None, :]).ravel()
                out += np.bincount(idx, (x * (wio * wh_)[None, :]).ravel(), 3 * n3)
    return out.reshape(3, NODES, NODES, NODES)


def peak_factors(e_n: np.ndarray, w_n: np.ndarray, target: np.ndarray) -> np.ndarray:
    """p (NODES, 3) over theta_h with which ``sum_n e_n p_n = target`` per channel: ``e_n``
    (NODES, 3) the table's energy on the nodes of theta_h (:func:`node_energies`), ``w_n``
    (NODES,) the solid angle there.

    Energy above the target is taken where the table's energy is: of all factors that meet
    it, ``ln p`` proportional to the table's energy per solid angle at each half-vector angle,
    ``r_n = e_n / w_n`` (scaled to a largest value of 1), is the one that changes ``ln T`` the
    least over the solid angle (to first order: the Lagrange condition of
    ``min sum_n w_n (ln p_n)^2`` with ``sum_n e_n p_n`` fixed), so the measured detail off the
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
    e0 = np.asarray(e_n, np.float64)
    w = np.asarray(w_n, np.float64)
    w = np.maximum(w, 1e-12 * max(float(w.max()), 1e-300))[:, None]
    want = np.asarray(target, np.float64)
    live = (e0.sum(axis=0) > 0.0) & np.isfinite(want) & (want > 0.0)
    want = np.where(live, want, 1.0)
    e0 = np.where(live, e0, 1.0)
    p = np.ones((NODES, 3))
    for _ in range(PEAK_ROUNDS):
        e = e0 * p
        over = e.sum(axis=0) > want * (1.0 + 1e-9)
        if not over.any():
            break
        r = e / w
        r = r / r.max(axis=0)
        mu = np.zeros(3)
        for _ in range(30):  # Newton from mu = 0: sum_n e_n exp(mu r_n) is increasing and
            er = e * np.exp(mu * r)  # convex in mu, so the steps approach the root from above
            g = er.sum(axis=0) - want
            step = g / np.maximum((er * r).sum(axis=0), 1e-300)
            mu = np.maximum(mu - np.where(over, step, 0.0), -1.0)
            if np.all(np.abs(step) < 1e-12) or np.all((mu <= -1.0) | ~over | (g <= 0)):
                break
        p = p * np.exp(np.where(over, mu, 0.0) * r)
    p = np.maximum(p, P_MIN)
    p = p * (want / (e0 * p).sum(axis=0))  # exact, uniform past the bound
    return np.clip(np.where(live, p, 1.0), Q_MIN, Q_MAX)


def energy_weights(weights, s, valid) -> np.ndarray:
    """(3, n): each sample's projected solid angle per unit coefficient, ``weights / s`` where
    measured (``s > 0``), 0 elsewhere (``weights`` (n,), ``s`` and ``valid`` (3, n))."""
    s = np.asarray(s, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(valid & (s > 0), np.asarray(weights, np.float64)[None, :] / s, 0.0)


def sample_energies(ws: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(3, n): the energy each sample of the coefficients ``x`` reflects, ``ws x`` with the
    weights of :func:`energy_weights`; 0 where unmeasured or not finite."""
    with np.errstate(invalid="ignore"):
        e = np.where(ws > 0, ws * x, 0.0)
    return np.where(np.isfinite(e), e, 0.0)


class LobeEnergy:
    """The factor table (ROWS, 3) that gives the transfer of an edit's lobe change alone the
    model's energy change, ``A_T / A_c = A_es / A_f`` per channel, on a sampling without
    incident slices: ``p`` by :func:`peak_factors`, and ``q <= 1`` where an incident angle
    would reflect more than :data:`ANGLE_TOLERANCE` above its own share,
    ``A_T(theta) <= (1 + tol) A_c(theta) A_es(theta) / A_f(theta)`` (:meth:`factors`).

    The lobe change alone is carried by the ratio (``w = 1``, :mod:`brdf_usd.edit.transfer`), so
    ``T_shape = c (es + eps) / (f + eps)``. Every albedo is a sum of projected-solid-angle
    energies over the same samples, so the sampling's own error cancels: where the measurement
    equals the fit, the factors are 1 (to the order of eps) however coarse the sampling. The
    samples are summed once per edit onto the nodes (:func:`node_tensor`), and every round
    works there; what does not depend on the edit is summed once, here.

    The ratio moves energy between incident angles as the measurement's residual does, and
    real siblings confirm it: holding every angle to its share lost them (gold-metallic-paint
    -> gold-metallic-paint3 1.25 -> 0.96, GGX). But a residual that is large where the edited
    lobe gains most, a measurement's noisy grazing samples under a widened lobe, would make
    an angle reflect more than it receives (chm_orange on the MERL grid, roughness x1.8:
    albedo 1.88 at 80 degrees for a share of 0.72): that excess is capped, and ``p`` then
    meets the total. Incident energies count both orders of each pair, half each (the table
    is reciprocal, the factor too).

    Parameters
    ----------
    wi, wo : (n, 3) sample directions.
    weights : (n,) their solid angles; ``s``, ``valid``, ``c``, ``f`` (3, n): their factors,
        validity, measured and fitted coefficients.
    kernels : sum onto the nodes with the numba pass (default); ``False``: numpy.
    """

    def __init__(self, wi, wo, weights, s, valid, c, f, kernels: bool = True):
        self.nodes = sample_nodes(wi, wo)
        self.s = np.asarray(s, np.float64)
        self.ws = energy_weights(weights, self.s, valid)
        self.c = np.asarray(c, np.float64)
        self.f = np.asarray(f, np.float64)
        self.kernels = bool(kernels)
        ec, ef = self._energy(self.c), self._energy(self.f)
        self.ac, self.af = ec.sum(axis=1), ef.sum(axis=1)
        self.bc, self.bf = self._by_angle(ec), self._by_angle(ef)
        self.w_n = node_energies(np.asarray(weights, np.float64), self.nodes[2])

    def _energy(self, x: np.ndarray) -> np.ndarray:
        return sample_energies(self.ws, x)

    def _by_angle(self, e: np.ndarray) -> np.ndarray:
        """(NODES, 3): the energy at each incident angle, both orders half each."""
        return 0.5 * (node_energies(e.T, self.nodes[0]) + node_energies(e.T, self.nodes[1]))

    def factors(self, es: np.ndarray, eps_rho) -> np.ndarray:
        """The factor table of an edit whose lobe-changed model is ``es`` (3, n)."""
        from .transfer import RATIO, transfer

        es = np.asarray(es, np.float64)
        t = transfer(RATIO, self.c, self.f, es, self.s * np.asarray(eps_rho)[:, None])
        ees = self._energy(es)
        with np.errstate(invalid="ignore", divide="ignore"):
            target = self.ac * ees.sum(axis=1) / self.af
            cap = (1.0 + ANGLE_TOLERANCE) * self.bc * self._by_angle(ees) / self.bf
        target = np.where((self.ac > 0) & (self.af > 0) & np.isfinite(target), target, np.nan)
        ok = np.isfinite(cap) & (self.bf > 0) & (self.bc > 1e-4 * self.bc.max(axis=0))
        h = node_tensor(self._energy(t), self.nodes, self.kernels)  # (3, a, b, c)
        q = np.ones((NODES, 3))
        for _ in range(ANGLE_ROUNDS):
            hq = h * q.T[:, :, None, None] * q.T[:, None, :, None]
            p = peak_factors(hq.sum(axis=(1, 2)).T, self.w_n, target)
            hp = hq * p.T[:, None, None, :]
            have = 0.5 * (hp.sum(axis=(2, 3)) + hp.sum(axis=(1, 3))).T  # (NODES, 3)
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

    The hat positions (:func:`sample_nodes`) are constants of a sampling: a MERL table's bins
    keep theirs in the array cache (:mod:`brdf_usd._array_cache`: computed once per machine),
    an RGL file's 8192 pairs take about a millisecond.

    Parameters
    ----------
    wi, wo : (N, 3) sample directions.
    valid : (3, N) measured coefficients.
    kernels : use the numba pass (default); ``False``: the numpy reference.
    parallel : the numba pass on all cores.
    """

    def __init__(self, wi, wo, valid, kernels: bool = True, parallel: bool = True):
        from .._array_cache import derived

        def nodes():
            return tuple(a for pair in sample_nodes(wi, wo) for a in pair)

        self.ji, self.ti, self.jo, self.to, self.jh, self.th = derived(
            "energy-nodes", (wi, wo), nodes)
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


def slice_balance(brdf, theta: np.ndarray, target: np.ndarray) -> np.ndarray:
    """q (NODES, 3) with which each incident angle ``theta`` (n,) of a measured ``brdf``,
    through its own reconstruction and by the verdict's quadrature
    (:func:`brdf_usd.physics.hemisphere_quadrature`), reflects ``target`` (n, 3) once scaled
    by ``q(theta_i) q(theta_o)``: :func:`balance` of its :func:`node_matrix`."""
    from ..physics import hemisphere_quadrature

    wi, wo, w = hemisphere_quadrature(theta)
    rho = np.asarray(brdf.evaluate(np.broadcast_to(wi, wo.shape), wo), np.float64)
    return balance(node_matrix(rho, w, wo[..., 2]), target, theta)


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
    "LobeEnergy",
    "Renormaliser",
    "balance",
    "compose",
    "energy_factor",
    "energy_weights",
    "half_cos",
    "hat_position",
    "interpolate",
    "node_energies",
    "node_matrix",
    "node_tensor",
    "peak_factors",
    "sample_energies",
    "sample_nodes",
    "slice_balance",
    "slice_target",
]
