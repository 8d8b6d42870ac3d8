"""Write any isotropic measured BRDF as an RGL tensor file: build the format's adaptive
parameterisation (Dupuy & Jakob 2018) for the material and sample the source there.

NDF from retro-reflection (the paper's Sec. 4, power iteration): for a microfacet surface the
retro-reflection is f(w, w) = F D(w) G1(w) / (4 cos^2 theta) with G1(w) = cos theta / sigma(w),
so D(w) is proportional to f(w, w) cos(theta) sigma(w), where the projected area
sigma(w) = int D(m) <w, m> dm depends on D itself. Iterating D <- f cos(theta) sigma[D],
normalised so that int D(m) cos(theta_m) dm = 1 (sigma(normal) = 1), converges in a few steps.
The retro-reflection is read from the data itself (no fitted model), so the sample placement
follows the measured lobe, diffuse floor included, as in the RGL database.

The parameterisation: ``ndf`` and ``sigma`` tables (2 x 128, isotropic rows) over
u = (sqrt(theta / (pi/2)), (phi + pi) / (2 pi)); per incident elevation theta_i the visible
NDF D_wi(h) = <wi, h> D(h) / sigma(wi) tabulated over the half-vector square (density
D_wi(h) 2 pi^2 u_x sin(theta_h) per unit u); the ``rgb`` samples sit at the forward warp of a
regular R x R grid of the sample square and hold c = rho(wi, wo) cos(theta_o) 4 sigma(wi) / D(h)
(the reconstruction multiplies by D / (4 sigma)); ``luminance`` (their Y) drives the renderer's
importance sampling. For a sharp lobe the visible NDF that places the samples is not D's alone:
:data:`LOBE_SHARE` of them go to the lobe's window (:func:`lobe_window`), where c changes fastest
(the format stores the placement, ``vndf``, apart from the D it multiplies by, ``ndf``).
Samples the source does not measure (below the horizon, holes, grazing incidence) are filled
with the nearest measured sample of their slice (then of the previous slice), so that
interpolation next to them reads measured values, and are left out of ``valid``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ...errors import OutputError
from ..base import MeasuredBrdf
from .brdf import LUMINANCE_WEIGHTS, RglBrdf
from .tensor import tensor_file
from .warp import HALF_PI, u2phi, u2theta

#: Nodes of the ``ndf`` and ``sigma`` tables along theta (as in the RGL database; the edit's
#: re-placement keeps it).
NDF_RESOLUTION = 128
#: Nodes of the NDF of a converted table (:func:`resample` of a source other than RGL):
#: u_j = j / 180 holds every MERL theta_h bin centre, (i + 1/2) / 90 in the same u (MERL's
#: sqrt(theta_h) axis), so the NDF is piecewise linear exactly where MERL's lookup is. A spike
#: a few bins wide (synthetic coat roughness 0.04) resampled onto 128 nodes is off by 25% between
#: them, near the mirror direction at any incidence; here by 1-2%.
MERL_NDF_RESOLUTION = 181
#: Nodes of each VNDF slice along each axis (as in the RGL database).
VNDF_RESOLUTION = 128
#: Default incident elevations (uniform in theta over [0, pi/2]) and sample-grid resolution.
THETA_COUNT = 24
RESOLUTION = 96
#: Power iterations of the retro-reflection NDF estimate.
POWER_ITERATIONS = 12
#: Smallest NDF value, relative to its peak (keeps every half vector reachable).
NDF_FLOOR = 1e-5
#: Weight of the uniform (cosine) NDF 1/pi mixed into the retro-reflection NDF: a defensive
#: mixture that keeps samples away from the lobe. On MERL tables at 96^2 it lowers the p95
#: error on random pairs from 1.1% to 0.5-0.7% (synthetic) and 6.8% to ~3.7%
#: (gold-metallic-paint) and leaves near-specular pairs unchanged (5% -> 20% all similar).
UNIFORM_MIX = 0.1
#: Share of a converted file's samples placed over its lobe's window (:func:`lobe_window`): the
#: visible NDF of each slice is (1 - share) D_wi + share (D w)_wi, each normalised, with the
#: window w(theta) = exp(-(theta / window)^2). A share of 0.5 / 0.65 / 0.75 / 0.85 gave
#: blue-acrylic a p95 near the mirror (MERL bin centres with theta_h < 4.4 deg, theta_i and
#: theta_o < 80 deg) of 11.4 / 10.9 / 10.7 / 10.4% and on random pairs 1.0 / 1.2 / 1.6 / 2.4%
#: (the broad remainder gets fewer samples).
LOBE_SHARE = 0.75
#: The window's width in half widths of the lobe (:func:`lobe_window`): 50 / 100 / 200 gave
#: blue-acrylic 11.2 / 11.4 / 14.0% near the mirror and 13.7 / 8.3 / 10.3% on the tests'
#: near-specular pairs (at a share of 0.5).
LOBE_WIDTHS = 100.0

Evaluate = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _spherical(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def _ring_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """int_0^{2 pi} max(0, a + b cos(phi)) dphi for b >= 0 (closed form)."""
    b = np.maximum(b, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi0 = np.arccos(np.clip(-a / b, -1.0, 1.0))
    part = 2.0 * (a * phi0 + b * np.sin(phi0))
    return np.where(a >= b, 2.0 * np.pi * a, np.where(a <= -b, 0.0, np.nan_to_num(part)))


def projected_area(ndf: np.ndarray, theta: np.ndarray, quadrature: int = 4096) -> np.ndarray:
    """sigma(theta) = int D(m) max(0, <w, m>) dm of an isotropic NDF table.

    ``ndf`` (n,) holds D at u_j = j / (n - 1) with theta_m = u^2 pi/2 (piecewise linear in u,
    as the reconstruction interpolates it); ``theta`` (M,) the elevations of w.
    """
    n = len(ndf)
    u = (np.arange(quadrature) + 0.5) / quadrature
    d = np.interp(u, np.linspace(0.0, 1.0, n), ndf)
    tm = u2theta(u)
    dtheta = np.pi * u / quadrature  # dtheta/du du
    t = np.asarray(theta, np.float64)[:, None]
    ring = _ring_integral(np.cos(t) * np.cos(tm), np.sin(t) * np.sin(tm))
    return (ring * d * np.sin(tm) * dtheta).sum(axis=1)


def retro_ndf(evaluate: Evaluate, resolution: int = NDF_RESOLUTION,
              iterations: int = POWER_ITERATIONS, mix: float = UNIFORM_MIX) -> np.ndarray:
    """The isotropic NDF (resolution,) at u_j = j / (resolution - 1) from retro-reflection.

    ``evaluate(wi, wo)`` gives rho (M, 3) in 1/sr; its luminance at wi = wo = w(theta_j) is
    the retro-reflection. Where it is not positive and finite (unmeasured), the nearest
    measured elevation's value is used. See the module docstring for the iteration. The
    result is (1 - ``mix``) D + ``mix`` / pi (:data:`UNIFORM_MIX`), normalised.
    """
    u = np.linspace(0.0, 1.0, resolution)
    theta = np.minimum(u2theta(u), HALF_PI - 1e-6)
    w = _spherical(theta, np.zeros_like(theta))
    retro = np.asarray(evaluate(w, w), np.float64) @ LUMINANCE_WEIGHTS
    ok = np.isfinite(retro) & (retro > 0)
    if not ok.any():
        raise OutputError("cannot write an RGL tensor file: the source has no positive "
                          "retro-reflection (all black or unmeasured), so no NDF can be built")
    retro = np.interp(u, u[ok], retro[ok])
    cos = np.cos(u2theta(u))
    d = retro * cos
    for _ in range(iterations):
        d = d / projected_area(d, np.zeros(1))[0]
        d = np.maximum(retro * cos * projected_area(d, u2theta(u)), 0.0)
    d = np.maximum(d, NDF_FLOOR * d.max())
    d = (1.0 - mix) * d / projected_area(d, np.zeros(1))[0] + mix / np.pi
    return d / projected_area(d, np.zeros(1))[0]


def vndf_density(ndf: np.ndarray, theta_i: np.ndarray,
                 resolution: int = VNDF_RESOLUTION, window: float | None = None,
                 share: float = 0.0) -> np.ndarray:
    """(T, resolution, resolution) visible-NDF densities over the half-vector square.

    Rows: u_y (phi_h - phi_i), columns: u_x (theta_h); D_wi(h) times the Jacobian of the
    square (up to a constant per slice, which the warp normalises away). With a ``window``
    (radians, :func:`lobe_window`) and a ``share`` > 0, each slice is the mixture
    (1 - share) D_wi + share (D w)_wi of the two densities normalised over the slice,
    w = exp(-(theta_h / window)^2): that share of the samples lies within about the window.
    """
    u = np.linspace(0.0, 1.0, resolution)
    ux, uy = np.meshgrid(u, u)  # (y, x)
    tm, pm = u2theta(ux), u2phi(uy)
    h = _spherical(tm, pm)
    d = np.interp(ux, np.linspace(0.0, 1.0, len(ndf)), ndf)
    ti = np.minimum(np.asarray(theta_i, np.float64), HALF_PI - 1e-6)
    wi = _spherical(ti, np.zeros_like(ti))
    dots = np.maximum(np.einsum("tc,yxc->tyx", wi, h), 0.0)
    density = dots * (d * ux * np.sin(tm))[None]
    if window is None or share <= 0.0:
        return density
    lobe = density * np.exp(-((tm / window) ** 2))[None]

    def unit(a: np.ndarray) -> np.ndarray:
        return a / np.maximum(a.sum(axis=(1, 2), keepdims=True), 1e-300)

    return (1.0 - share) * unit(density) + share * unit(lobe)


def lobe_width(ndf: np.ndarray) -> float:
    """The half width at half maximum (radians) of an isotropic NDF table (n,) over u
    (:func:`retro_ndf`'s layout), the crossing interpolated linearly in u; pi/2 where the NDF
    never falls to half its value at the normal."""
    d = np.asarray(ndf, np.float64)
    u = np.linspace(0.0, 1.0, len(d))
    below = np.flatnonzero(d < 0.5 * d[0])
    if below.size == 0 or below[0] == 0:
        return HALF_PI
    j = int(below[0])
    f = (d[j - 1] - 0.5 * d[0]) / (d[j - 1] - d[j])
    return float(u2theta(u[j - 1] + f * (u[j] - u[j - 1])))


def lobe_window(ndf: np.ndarray, widths: float = LOBE_WIDTHS) -> float:
    """The angular window (radians) that gets :data:`LOBE_SHARE` of a converted file's samples:
    ``widths`` (:data:`LOBE_WIDTHS`) half widths of the lobe (:func:`lobe_width`).

    Why: the stored samples are c = rho cos(theta_o) 4 sigma / D, interpolated between
    samples. Where rho follows D (one microfacet lobe) c is smooth and placing by D is right,
    but a sharp lobe over a broad base (a clear coat: blue-acrylic, the phenolics) brings its
    own Fresnel, so c steps from the lobe's F(theta_d) / F(0) to the base's ~1 over a few
    degrees. Placed by D, that step got 4-6% of the samples (blue-acrylic: 87% sat beyond 10
    degrees, on its diffuse base) and the p95 near the mirror was 29% (specular-white-phenolic
    72%); a finer grid does not help within the reader's 2^18 samples (blue-acrylic at
    24 x 104^2: 26.5%, 16 x 128^2: 23.4%; even 48 x 256^2, 12 times that, left 13.7%). The
    window follows the lobe: 8-9 degrees for the spikes of the MERL set (half widths of
    0.08-0.09 degrees), 155 degrees for nickel and more for broader lobes, where it covers
    the hemisphere and the placement is D's own.
    """
    return widths * lobe_width(ndf)


#: The reciprocal order of a resampled pair (``resample(reciprocal=True)``) counts where its
#: outgoing direction is at most 85 degrees from the normal.
COS_RECIPROCAL = float(np.cos(np.radians(85.0)))


def _measured_values(source: MeasuredBrdf, evaluate: Evaluate, wi: np.ndarray,
                     wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rho (M, 3), measured (M,)) of pairs: ``evaluate`` where ``source`` measures them and the
    value is finite."""
    if isinstance(source, RglBrdf) and evaluate == source.evaluate:  # one lookup, both
        rho, ok = source.evaluate_measured(wi, wo)
        rho = np.asarray(rho, np.float64)
        ok = ok & (wi[:, 2] > 0) & (wo[:, 2] > 0)
    else:
        rho = np.asarray(evaluate(wi, wo), np.float64)
        ok = measured_at(source, wi, wo)
    return rho, ok & np.isfinite(rho).all(axis=1)


def refill(brdf: RglBrdf) -> RglBrdf:
    """``brdf`` with every unmeasured sample holding the nearest measured one of its slice
    (:func:`_fill`) and the luminance recomputed from the colours: what a renderer, which
    reads every sample, sees at the edge of the measured domain follows the measurement (an
    edit changes measured samples only)."""
    c = np.moveaxis(np.asarray(brdf.rgb[0], np.float64), 1, -1)  # (T, R, R, 3)
    c = _fill(c, brdf.valid[:, 0].reshape(brdf.shape))
    lum = np.maximum(c @ LUMINANCE_WEIGHTS, 0.0)
    lum = lum + 1e-6 * max(float(lum.max()), 1e-30)  # never an all-zero sampling density
    return brdf.with_samples(np.moveaxis(c, -1, 1)[None].astype(np.float32),
                             lum[None].astype(np.float32))


def _fill(c: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Unmeasured samples (T, R, R, 3) take the nearest measured one of their slice (or the
    previous slice's value where a slice has none)."""
    from scipy.ndimage import distance_transform_edt

    out = c.copy()
    for t in range(len(c)):
        if ok[t].any():
            _, (iy, ix) = distance_transform_edt(~ok[t], return_indices=True)
            out[t] = c[t][iy, ix]
        elif t > 0:
            out[t] = out[t - 1]
    return out


def measured_at(source: MeasuredBrdf, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """(M,) bool: where ``source`` holds a measurement for the pairs (nearest sample)."""
    from ..merl import MerlBrdf, bin_indices, flat_index

    above = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    if isinstance(source, RglBrdf):
        return source.evaluate_measured(wi, wo)[1] & above
    if isinstance(source, MerlBrdf):
        idx = flat_index(*bin_indices(wi, wo))
        return source.valid[idx, 0] & above
    return above


def parameterisation(ndf: np.ndarray, theta_i: np.ndarray, resolution: int,
                     description: str = "", vndf: np.ndarray | None = None) -> dict:
    """The tensor-file fields of a parameterisation, the ``rgb``/``luminance`` placeholders;
    ``vndf`` (T, H, W): the placement (default: D's own, :func:`vndf_density`)."""
    n_t = len(theta_i)
    u = np.linspace(0.0, 1.0, len(ndf))
    sigma = projected_area(ndf, u2theta(u))
    vndf = vndf_density(ndf, theta_i) if vndf is None else vndf
    return {
        "version": np.array([1, 0], np.uint32),
        "description": description,
        "phi_i": np.zeros(1, np.float32),
        "theta_i": np.asarray(theta_i, np.float32),
        "sigma": np.repeat(sigma[None], 2, axis=0).astype(np.float32),
        "ndf": np.repeat(np.asarray(ndf)[None], 2, axis=0).astype(np.float32),
        "vndf": vndf[None].astype(np.float32),
        "luminance": np.ones((1, n_t, resolution, resolution), np.float32),
        "rgb": np.zeros((1, n_t, 3, resolution, resolution), np.float32),
        "jacobian": np.ones(1, np.uint8),
        "valid": np.full((n_t * resolution * resolution + 7) // 8, 255, np.uint8),
    }


def resample(source: MeasuredBrdf, ndf: np.ndarray | None = None,
             theta_i: np.ndarray | None = None, resolution: int | None = None,
             description: str | None = None,
             evaluate: Evaluate | None = None, reciprocal: bool = False,
             lobe_share: float | None = None) -> RglBrdf:
    """The RGL tensor file of a measured BRDF (in memory; ``.save(path)`` writes it).

    Parameters
    ----------
    source : an isotropic measured BRDF (MERL, RGL, ...).
    ndf : the isotropic NDF table to place the samples with (see :func:`retro_ndf`); default:
        an RGL source's own, else the retro-reflection NDF of the source's data at
        :data:`MERL_NDF_RESOLUTION` nodes.
    theta_i : incident elevations (increasing, within [0, pi/2]); default: an RGL source's
        own, else :data:`THETA_COUNT` uniform ones.
    resolution : R of the R x R sample grid per elevation (default: an RGL source's own, else
        :data:`RESOLUTION`). With all three of an RGL source's, the samples land on its own
        (the round trip reproduces it to float32 rounding).
    description : the file's description (default: names the source).
    evaluate : rho(wi, wo) to sample instead of ``source.evaluate`` (an edited BRDF);
        ``source`` then only says where the data is measured.
    reciprocal : sample the reciprocal part of the measurement: each pair (wi, wo) holds the
        mean of what is measured at (wi, wo) and at (wo, wi), each weighted by its outgoing
        cosine (the value of an order is measured times cos theta_o and divided by it, so
        near the horizon it is noise; the other order only up to :data:`COS_RECIPROCAL`),
        and counts as measured where either is (a measurement
        of one order is one of the other, physically). An RGL
        gonioreflectometer measures each incident slice over its own outgoing domain, so the
        two orders differ where one lies outside it (vch_silk_blue: 11% of the verdict's
        pairs), and a table re-placed for an edit would carry the measurement's asymmetry
        at the pairs the edit brightens.
    lobe_share : share, in [0, 1), of the samples placed over the lobe's window
        (:func:`lobe_window` of the NDF, :func:`vndf_density`); default :data:`LOBE_SHARE`
        where the writer builds the NDF itself, 0 (D's own placement) where ``ndf`` is
        given. An RGL source with its own NDF and elevations keeps its own placement (its
        ``vndf``).
    """
    if getattr(source, "isotropic", True) is False:
        raise OutputError("cannot write an anisotropic BRDF as an RGL tensor file (this writer "
                          "makes isotropic files, phi_i with one entry)")
    evaluate = evaluate or source.evaluate
    vndf = None
    if isinstance(source, RglBrdf):
        if ndf is None and theta_i is None and not lobe_share:
            vndf = np.asarray(source._vndf_raw[0], np.float64)  # its own placement
        ndf = source.ndf[0] if ndf is None else ndf
        theta_i = source.theta_i if theta_i is None else theta_i
        resolution = resolution or source.resolution
    if ndf is None:
        ndf = retro_ndf(evaluate, resolution=MERL_NDF_RESOLUTION)
        lobe_share = LOBE_SHARE if lobe_share is None else lobe_share
    theta_i = (np.linspace(0.0, HALF_PI, THETA_COUNT) if theta_i is None
               else np.asarray(theta_i, np.float64))
    resolution = resolution or RESOLUTION
    if description is None:
        where = f" {source.path.name}" if source.path is not None else ""
        description = f"resampled from {source.format}{where} by brdf_usd"
    if lobe_share:
        vndf = vndf_density(ndf, theta_i, window=lobe_window(ndf), share=lobe_share)
    fields = parameterisation(ndf, theta_i, resolution, description, vndf=vndf)
    geometry = RglBrdf(tensor_file(fields))
    wi, wo = geometry.directions
    s = geometry.factors[:, 0]
    rho, ok = _measured_values(source, evaluate, wi, wo)
    if reciprocal:
        rho_b, ok_b = _measured_values(source, evaluate, wo, wi)
        # each order weighted by its outgoing cosine, by which its value was divided
        wa = np.where(ok, wo[:, 2], 0.0)[:, None]
        wb = np.where(ok_b & (wi[:, 2] >= COS_RECIPROCAL), wi[:, 2], 0.0)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = (wa * np.where(ok[:, None], rho, 0.0)
                    + wb * np.where(ok_b[:, None], rho_b, 0.0)) / (wa + wb)
        ok = (ok | ok_b) & ((wa + wb)[:, 0] > 0)
        rho = np.where(ok[:, None], mean, rho)
    ok &= s > 0
    c = np.where(ok[:, None], np.maximum(rho, 0.0) * s[:, None], 0.0)
    fields["rgb"] = np.moveaxis(c.reshape((*geometry.shape, 3)), -1, 1)[None].astype(np.float32)
    fields["luminance"] = np.zeros((1, *geometry.shape), np.float32)
    fields["valid"] = np.packbits(ok)
    raw = RglBrdf(tensor_file(fields))
    for name in ("vndf", "_geometry", "factors", "directions"):  # same placement
        raw.__dict__[name] = geometry.__dict__[name]
    out = refill(raw)
    out.source = source.source or source.path
    return out


#: Share of a re-placed file's samples that follow the edited model's NDF; the rest follow
#: the source's own, which is where the source's detail is (:func:`placement_ndf`). The
#: transfer carries that detail into the edit (chm_orange's measured peak, far sharper than
#: its fitted lobe, holds most of its grazing energy): on chm_orange's roughness 0.048 ...
#: 0.043 a quarter kept every 2% step within 1% of max albedo, a half did not (2.2%).
EDITED_SHARE = 0.25
#: Width (NDF table nodes) of the smoothing that separates the source NDF's fine structure
#: from its shape (:func:`placement_ndf`).
NDF_SMOOTHING = 3.0
#: A re-placed file's incident elevations: the source's, plus one every this many degrees
#: (the plausibility check's angles, :data:`brdf_usd.physics.THETA_I`).
REPLACE_STEP_DEG = 5.0
#: A re-placed file's sample grid, relative to the source's (an RGL source's R; the
#: writer's :data:`RESOLUTION` otherwise).
REPLACE_SCALE = 2


def placement_ndf(source_ndf: np.ndarray, edited_ndf: np.ndarray,
                  share: float = EDITED_SHARE) -> np.ndarray:
    """The NDF that places the samples of an edited table: ``(1 - share) D_s + share D_e
    D_s / smooth(D_s)``, normalised, from the source's NDF ``D_s`` and the edited model's
    ``D_e`` (both (n,) over u, :func:`retro_ndf`'s layout).

    The edited lobe gets ``share`` of the samples and the source's own features (a measured
    peak sharper than the fitted lobe, which the transfer carries into the edit) keep the
    rest. ``D_e`` carries the source's node-to-node structure (``D_s`` over its smoothed
    self, in log space): the reconstruction multiplies the samples by the NDF, so the source
    function's fine structure along theta_h stays in the NDF and not between the samples.
    The result depends continuously on ``D_e``, so on the edit.
    """
    from scipy.ndimage import gaussian_filter1d

    def unit(d):
        d = np.maximum(np.asarray(d, np.float64), 0.0)
        return d / projected_area(d, np.zeros(1))[0]

    src = unit(source_ndf)
    floor = np.maximum(src, NDF_FLOOR * src.max())
    smooth = np.exp(gaussian_filter1d(np.log(floor), NDF_SMOOTHING, mode="nearest"))
    return unit((1.0 - share) * src + share * unit(edited_ndf) * floor / smooth)


def replacement_grid(measured: MeasuredBrdf) -> tuple[np.ndarray, int]:
    """(theta_i, R) of a re-placed file. An RGL source: its incident elevations, plus one
    every :data:`REPLACE_STEP_DEG` where they lie farther apart, and :data:`REPLACE_SCALE`
    times its grid up to the writer's :data:`RESOLUTION` (the source is resampled between
    its own samples: the new grid must be finer to follow it). Another source: the writer's
    own grid (:data:`THETA_COUNT`, :data:`RESOLUTION`). Never more samples than the reader
    takes (:data:`~brdf_usd.measured.rgl.tensor.MAX_SAMPLES`, the memory budget): a source
    already at that bound keeps a grid within it."""
    if not isinstance(measured, RglBrdf):
        return np.linspace(0.0, HALF_PI, THETA_COUNT), RESOLUTION
    theta = np.minimum(measured.theta_i, HALF_PI)
    step = np.radians(REPLACE_STEP_DEG)
    if len(theta) > 1 and np.max(np.diff(theta)) > step + 1e-6:
        theta = np.unique(np.concatenate([theta, np.arange(0.0, HALF_PI + 1e-9, step)]))
        theta = theta[np.concatenate([[True], np.diff(theta) > 1e-6])]  # float32 copies
    from .tensor import MAX_SAMPLES

    r = measured.resolution
    budget = int(np.sqrt(MAX_SAMPLES // len(theta)))
    return theta, min(max(r, min(REPLACE_SCALE * r, RESOLUTION)), budget)


__all__ = ["EDITED_SHARE", "LOBE_SHARE", "LOBE_WIDTHS", "MERL_NDF_RESOLUTION", "NDF_RESOLUTION",
           "RESOLUTION", "THETA_COUNT", "UNIFORM_MIX", "VNDF_RESOLUTION", "lobe_width",
           "lobe_window", "measured_at", "parameterisation", "placement_ndf", "projected_area",
           "replacement_grid", "resample", "retro_ndf", "vndf_density"]
