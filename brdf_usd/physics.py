"""Physical plausibility: directional albedo (energy) and reciprocity.

The directional albedo of a BRDF at incident direction wi is
``a(wi) = integral over the upper hemisphere of rho(wi, wo) cos(theta_o) dwo``; a passive surface
has ``a <= 1`` in every channel for every wi. Incident directions lie in the x-z plane
(``phi_i = 0``), which covers every isotropic BRDF.

Quadrature (deterministic, vectorized, see :func:`hemisphere_quadrature`): a polar grid of
the outgoing directions centred on the mirror direction r of wi.

- The angle ``alpha`` from r runs over ``[0, pi/2 + theta_i]`` (the farthest point of the upper
  hemisphere) through ``alpha = alpha0 (exp(u L) - 1)``, u uniform, 2-point Gauss-Legendre per
  cell: every lobe width from ``alpha0`` = 1e-5 rad to the whole hemisphere gets the same
  relative resolution (mirror-like and diffuse lobes alike).
- Each alpha ring is sampled only over its arc above the horizon, so the horizon lies on the
  grid's boundary instead of cutting through cells.
- Along the arc, the nodes follow an even mixture of the uniform density and one clustered
  around the plane of incidence by the aspect ratio cos(theta_i) of half-vector lobes seen
  from wi (which become thin streaks at grazing incidence).
- Weights are renormalized per incident angle so that ``sum(w cos_o) = pi`` exactly: a
  Lambertian BRDF's albedo is its diffuse colour to rounding.

Accuracy, measured against closed forms (cosine powers, normalized Phong lobes of exponent 1 to
1e6, GGX's mirror limit) and against a 16x finer grid (GGX roughness 0.01 to 1,
Ashikhmin-Shirley exponent 1 to 1e5, ABC fits of MERL materials): relative error below 5e-3,
typically 3e-4, for theta_i from 0 to 89 degrees, with 8192 nodes per incident angle.

>>> import numpy as np
>>> from brdf_usd.models import LAMBERT, MODELS
>>> from brdf_usd.physics import model_albedo
>>> theta = np.radians([0.0, 45.0, 85.0])
>>> model_albedo(LAMBERT, {"diffuse": (0.8, 0.5, 0.2)}, theta).round(6).tolist()
[[0.8, 0.5, 0.2], [0.8, 0.5, 0.2], [0.8, 0.5, 0.2]]
>>> metal = {"diffuse": 0.0, "specular": 1.0, "roughness": 0.3}       # a perfect conductor
>>> bool(np.all(model_albedo(MODELS["ggx"], metal, theta) <= 1.0))    # masking loses energy
True
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache, partial

import numpy as np

from .errors import ParameterValueError

RhoFn = Callable[[np.ndarray, np.ndarray], np.ndarray]

#: A directional albedo above this, in any channel at any incident angle, is implausible.
#: 1 % over 1 covers the quadrature error (< 0.5 %, typically 0.03 %, see the module
#: docstring) and the measurement noise and interpolation error of tabulated data.
ALBEDO_TOLERANCE = 1.0 + 0.01
#: A relative RMS difference between rho(wi, wo) and rho(wo, wi) above this is non-reciprocal.
#: Measurements are not exactly reciprocal: 14 RGL tensor-file measurements give 0 to 0.066
#: (chm_orange); MERL tables are reciprocal by construction (phi_d folding).
RECIPROCITY_TOLERANCE = 0.10
#: An edit fails reciprocity where it raises the error above this many times the source's own
#: (and above :data:`RECIPROCITY_TOLERANCE`): a measurement that is itself non-reciprocal is
#: not an edit's fault (:func:`verdict`).
RECIPROCITY_GROWTH = 1.5
#: Incident angles (radians) :func:`plausibility` checks by default: 0 to 85 degrees by 5.
THETA_I = np.radians(np.arange(0.0, 86.0, 5.0))
#: The dense grid of incident angles on which every fit is plausible: 0 to 85 degrees (the range
#: :func:`verdict` judges) by 1.
DENSE_THETA_I = np.radians(np.arange(0.0, 86.0, 1.0))
#: Gauss-Legendre nodes of :func:`hemispherical_albedo` (relative error ~1e-4 on models, ~5e-4
#: on measured tables, against a 0.25 degree grid).
N_HEMISPHERE = 12

#: Quadrature resolution: cells in alpha (2 nodes each) and nodes along each azimuth arc.
N_ALPHA = 64
N_AZIMUTH = 64

#: The angle sets (as bytes) that are the package's own, the same in every process: their
#: quadratures, and the models' geometry over them, are kept in the array cache
#: (:mod:`brdf_usd._array_cache`). Any other set (an RGL file's incident slices, a caller's
#: angles) is computed in each process, so that the cache does not grow with every file.
_SHARED_ANGLES: set[bytes] = set()


def share_angles(theta_i: np.ndarray) -> None:
    """Count ``theta_i`` (radians) among the package's own angle sets (see ``_SHARED_ANGLES``)."""
    _SHARED_ANGLES.add(np.asarray(theta_i, np.float64).reshape(-1).tobytes())


def angle_constant(prefix: str, theta_i: np.ndarray | bytes, build: Callable, detail: str = ""
                   ) -> tuple[np.ndarray, ...]:
    """``build()``'s arrays over the incident angles ``theta_i``, read-only: kept in the array
    cache (:func:`brdf_usd._array_cache.constant`, named ``prefix``, a digest of the angles and
    ``detail``) where they are one of the package's own sets (:func:`share_angles`), else built
    in this process."""
    import hashlib

    from ._array_cache import constant, read_only

    key = theta_i if isinstance(theta_i, bytes) else (
        np.asarray(theta_i, np.float64).reshape(-1).tobytes())
    if key not in _SHARED_ANGLES:
        return read_only(build())
    name = f"{prefix}@{hashlib.sha256(key).hexdigest()[:20]}"
    return constant(f"{name}@{detail}" if detail else name, build)


share_angles(THETA_I)
share_angles(DENSE_THETA_I)
#: Smallest lobe half-width (radians) the alpha map resolves with full relative resolution.
ALPHA0 = 1e-5
#: Smallest aspect ratio of the azimuth map (cos(theta_i) otherwise, see the code).
K_MIN = 0.05
#: Inversion of the azimuth map: bisection steps, then Newton steps inside the bracket.
BISECTIONS = 8
NEWTON_STEPS = 3


def incident_directions(theta_i: np.ndarray) -> np.ndarray:
    """Unit incident directions (n, 3) in the x-z plane at polar angles ``theta_i``."""
    t = np.asarray(theta_i, np.float64).reshape(-1)
    return np.stack([np.sin(t), np.zeros_like(t), np.cos(t)], axis=-1)


def hemisphere_quadrature(
    theta_i: np.ndarray, n_alpha: int = N_ALPHA, n_azimuth: int = N_AZIMUTH
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodes and weights for ``integral rho(wi, wo) cos_o dwo`` at each incident angle.

    Returns
    -------
    wi : (n, 1, 3) incident directions.
    wo : (n, m, 3) outgoing nodes above the horizon, m = 2 n_alpha n_azimuth.
    w : (n, m) weights including cos_o; ``sum(w * rho)`` is the albedo, and ``sum(w) == pi``
        (renormalized so that constants integrate exactly). Cached and read-only.
    """
    theta = np.asarray(theta_i, np.float64).reshape(-1)
    if not np.all(np.isfinite(theta)) or np.any(theta < 0) or np.any(theta > math.pi / 2):
        raise ParameterValueError(
            f"theta_i must be finite angles in [0, pi/2] radians, got {theta_i!r}"
        )
    return _quadrature(theta.tobytes(), int(n_alpha), int(n_azimuth))


def _azimuth_nodes(bm: np.ndarray, k: np.ndarray, n_azimuth: int):
    """Azimuth nodes and weights (m, n_azimuth) of rings of half-width ``bm`` (m, 1) around
    the mirror direction, for lobes of aspect ``k`` (m, 1): midpoints in the CDF of an even
    mixture of the uniform density and that of ``tan(b) = k tan(b')``, ``b'`` uniform,
    inverted by bisection and Newton steps (see :func:`_quadrature`)."""
    bp_max = np.arctan2(np.sin(bm), k * np.cos(bm))

    def cdf(b):  # in [-1, 1] over [-b_max, b_max]
        return 0.5 * (b / bm) + 0.5 * (np.arctan2(np.sin(b), k * np.cos(b)) / bp_max)

    def density(b):  # d cdf / d b
        return 0.5 / bm + 0.5 * k / ((k * np.cos(b)) ** 2 + np.sin(b) ** 2) / bp_max

    target = (np.arange(n_azimuth) + 0.5) / n_azimuth * 2.0 - 1.0
    lo = np.broadcast_to(-bm, (bm.shape[0], n_azimuth)).copy()
    hi = np.broadcast_to(bm, lo.shape).copy()
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        below = cdf(mid) < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    beta = 0.5 * (lo + hi)
    for _ in range(NEWTON_STEPS):  # polish inside the bracket
        beta = np.clip(beta - (cdf(beta) - target) / density(beta), lo, hi)
    return beta, (2.0 / n_azimuth) / density(beta)


@lru_cache(maxsize=8)
def _quadrature(theta_bytes: bytes, n_alpha: int, n_azimuth: int):
    """:func:`_quadrature_arrays`, read-only; kept in the array cache for the package's own
    angle sets (:func:`angle_constant`)."""
    return angle_constant("quadrature", theta_bytes,
                          partial(_quadrature_arrays, theta_bytes, n_alpha, n_azimuth),
                          f"{n_alpha}x{n_azimuth}")


def _quadrature_arrays(theta_bytes: bytes, n_alpha: int, n_azimuth: int):
    theta = np.frombuffer(theta_bytes, np.float64)
    wi = incident_directions(theta)
    st, ct = wi[:, 0], wi[:, 2]
    # Frame around the mirror direction r = (-sin t, 0, cos t): t1 in the plane, t2 = y.
    r = np.stack([-st, np.zeros_like(st), ct], axis=-1)
    t1 = np.stack([ct, np.zeros_like(st), st], axis=-1)
    alpha_max = math.pi / 2 + theta
    big_l = np.log1p(alpha_max / ALPHA0)[:, None]  # (n, 1)
    # alpha = ALPHA0 (exp(u L) - 1), u in [0, 1]: n_alpha cells, 2-point Gauss-Legendre each.
    g = 0.5 / math.sqrt(3.0)
    u = ((np.arange(n_alpha)[:, None] + 0.5 + np.array([-g, g])) / n_alpha).ravel()
    growth = np.exp(u[None, :] * big_l)
    alpha = ALPHA0 * (growth - 1.0)  # (n, 2 n_alpha)
    w_alpha = np.sin(alpha) * ALPHA0 * big_l * growth * (0.5 / n_alpha)
    # Only the arc of each alpha ring above the horizon is sampled, so the horizon lies on node
    # boundaries: z = cos(a) cos(t) + sin(a) cos(b) sin(t) > 0  <=>  |b| < b_max(a).
    with np.errstate(divide="ignore", invalid="ignore"):
        c = -np.cos(alpha) * ct[:, None] / (np.sin(alpha) * st[:, None])
    b_max = np.arccos(np.clip(np.nan_to_num(c, nan=-1.0), -1.0, 1.0))
    # Half-vector lobes seen from wi are ellipses of aspect cos(theta_i) around r, long in the
    # plane of incidence (b = 0). The azimuth nodes follow an even mixture of the uniform density
    # and the density of tan(b) = k tan(b'), b' uniform, clustered near b = 0 and pi:
    # midpoints in the mixture's CDF, inverted by bisection and Newton steps (_azimuth_nodes).
    # Rings wholly above the horizon (b_max = pi: nine in ten of them) share their nodes at one
    # incident angle, so the inversion runs once per angle for them and per ring for the rest
    # (the same values, bit for bit, 5x faster at the 86 angles of DENSE_THETA_I), and so do
    # their cosines and sines.
    k = np.maximum(ct, K_MIN)[:, None]
    full = b_max == math.pi
    shape = (*b_max.shape, n_azimuth)
    w_beta, cb, sb = np.empty(shape), np.empty(shape), np.empty(shape)
    fb, fw = _azimuth_nodes(np.full((theta.size, 1), math.pi), k, n_azimuth)
    w_beta[:], cb[:], sb[:] = fw[:, None, :], np.cos(fb)[:, None, :], np.sin(fb)[:, None, :]
    part = ~full
    if part.any():
        kp = np.broadcast_to(k, b_max.shape)[part][:, None]
        pb, w_beta[part] = _azimuth_nodes(b_max[part][:, None], kp, n_azimuth)
        cb[part], sb[part] = np.cos(pb), np.sin(pb)
    ca, sa = np.cos(alpha)[..., None], np.sin(alpha)[..., None]
    y = np.array([0.0, 1.0, 0.0])
    # wo = ca r + sa (cb t1 + sb y), component by component with one temporary (the same
    # operations: a one-shot process pays for every fresh page it touches)
    wo = np.empty((*shape, 3))
    tmp = np.empty(shape)
    for j in range(3):
        o = wo[..., j]
        np.multiply(cb, t1[:, j, None, None], out=o)
        o += np.multiply(sb, y[j], out=tmp)
        o *= sa
        o += np.multiply(ca, r[:, j, None, None], out=tmp[:, :, :1])
    wo = wo.reshape(theta.size, -1, 3)
    cos_o = np.clip(wo[..., 2], 0.0, None)
    w = (w_alpha[..., None] * w_beta).reshape(theta.size, -1) * cos_o
    w *= math.pi / w.sum(axis=1, keepdims=True)
    return wi[:, None, :], wo, w


def albedo(
    brdf, theta_i: Sequence[float] | np.ndarray, n_alpha: int = N_ALPHA,
    n_azimuth: int = N_AZIMUTH,
) -> np.ndarray:
    """Directional albedo (n, 3) at incident polar angles ``theta_i`` (radians, phi_i = 0).

    Parameters
    ----------
    brdf : a callable ``rho(wi, wo) -> (..., 3)`` broadcasting over leading dimensions (values
        below the horizon are ignored), or a measured BRDF (its ``evaluate`` is used).
    theta_i : incident polar angles in [0, pi/2].
    n_alpha, n_azimuth : quadrature resolution (see the module docstring for its accuracy).

    NaN values of rho propagate: the albedo of that incident angle is NaN.
    """
    rho_fn = _as_callable(brdf)
    wi, wo, w = hemisphere_quadrature(theta_i, n_alpha, n_azimuth)
    above = wo[..., 2] > 0
    rho = np.asarray(rho_fn(np.broadcast_to(wi, wo.shape), wo), np.float64)
    if rho.shape[-1:] != (3,) or rho.shape[:-1] != wo.shape[:-1]:
        rho = np.broadcast_to(rho, (*wo.shape[:-1], 3))
    rho = np.where(above[..., None], rho, 0.0)
    return np.einsum("nm,nmc->nc", w, rho)


def model_albedo(model, params: Mapping | None, theta_i, rho=None) -> np.ndarray:
    """Directional albedo (n, 3) of an analytic model (a :class:`Model` or a registry name).

    Models with an edit kernel (GGX, Ashikhmin-Shirley, ABC) are evaluated by it at the
    quadrature nodes, whose geometry is computed once per process: about 15x faster than
    ``Model.evaluate``, with the same values to rounding (the tests compare them). ``rho``:
    another evaluator of the same kernel values, ``rho(params, wi, wo)`` (3, n) or None (an
    edit's own kernel, :meth:`brdf_usd.edit._kernels.FastPath.rho_at`, so that an edit
    compiles one lobe kernel).
    """
    m = _model(model)
    p = m.check(params)
    rho = _kernel_rho(m, p, theta_i, rho)
    if rho is None:
        return albedo(lambda wi, wo: m.evaluate(p, wi, wo), theta_i)
    _, _, w = hemisphere_quadrature(theta_i)
    return np.einsum("nm,cnm->nc", w, rho.reshape(3, *w.shape))


def _kernel_rho(m, p, theta_i, rho=None) -> np.ndarray | None:
    if rho is None:
        try:
            from .models._kernels import model_rho
        except ImportError:  # numba missing
            return None
        rho = partial(model_rho, m)
    wi, wo = _flat_nodes(np.asarray(theta_i, np.float64).reshape(-1).tobytes())
    return rho(p, wi, wo)


@lru_cache(maxsize=8)
def _flat_nodes(theta_bytes: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The quadrature's nodes at incident angles ``theta_bytes`` as (N, 3) arrays (default
    resolution), read-only, cached: the kernels' geometry cache is keyed by the arrays'
    identity (and, for the package's own angle sets, kept in the array cache with them)."""

    def build():
        wi, wo, _ = hemisphere_quadrature(np.frombuffer(theta_bytes, np.float64))
        return (np.ascontiguousarray(np.broadcast_to(wi, wo.shape).reshape(-1, 3)),
                np.ascontiguousarray(wo.reshape(-1, 3)))

    return angle_constant("quadrature-nodes", theta_bytes, build)


def measured_albedo(measured, theta_i, interpolation: str = "linear") -> np.ndarray:
    """Directional albedo (n, 3) of a measured BRDF through its ``evaluate``."""
    return albedo(lambda wi, wo: measured.evaluate(wi, wo, interpolation), theta_i)


def incidence_quadrature(n: int = N_HEMISPHERE) -> tuple[np.ndarray, np.ndarray]:
    """Incident angles (n,) and weights (n,) of the hemispherical albedo.

    ``H = (1 / pi) integral a(wi) cos_i dwi = integral_0^(pi/2) a(theta) sin(2 theta) dtheta``,
    by Gauss-Legendre in theta: ``H = sum weight * a(theta)``; the weights sum to 1.
    """
    x, w = np.polynomial.legendre.leggauss(int(n))
    theta = (x + 1.0) * (math.pi / 4)
    weight = w * (math.pi / 4) * np.sin(2.0 * theta)
    if n == N_HEMISPHERE:
        share_angles(theta)
    return theta, weight / weight.sum()


def hemispherical_albedo(subject, params: Mapping | None = None) -> np.ndarray:
    """Hemispherical (bi-hemispherical, "white-sky") albedo (3,): the directional albedo
    averaged over incident directions with weight cos_i / pi, what the material reflects of
    uniform light.

    ``subject``: a measured BRDF, a model (or model name, with ``params``) or a callable.
    """
    theta, weight = incidence_quadrature()
    if isinstance(subject, str) or _is_model(subject):
        a = model_albedo(subject, params, theta)
    else:
        a = albedo(subject, theta)
    return weight @ a


def reciprocity_pairs(n_theta: int = 8, n_phi: int = 12, max_deg: float = 80.0):
    """A deterministic set of direction pairs (wi, wo), each (n_theta n_phi)^2 x 3.

    Directions on a polar grid (theta from 5 degrees to ``max_deg``, phi over the full circle,
    offset so no pair is exactly mirror- or retro-symmetric); every ordered pair of them.
    """
    theta = np.radians(np.linspace(5.0, max_deg, n_theta))
    phi = (np.arange(n_phi) + 0.25) * (2 * math.pi / n_phi)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(len(d)), np.arange(len(d)), indexing="ij")
    keep = i.ravel() != j.ravel()
    return d[i.ravel()[keep]], d[j.ravel()[keep]]


def reciprocity_error(brdf, pairs: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """Relative RMS difference of rho(wi, wo) and rho(wo, wi), the worst channel.

    ``sqrt(sum (a - b)^2) / sqrt(sum ((a + b) / 2)^2)`` over the direction pairs (by default
    :func:`reciprocity_pairs`), with a = rho(wi, wo), b = rho(wo, wi); 0 for a reciprocal BRDF
    and for one that is zero everywhere. Non-finite values are left out.
    """
    rho_fn = _as_callable(brdf)
    wi, wo = reciprocity_pairs() if pairs is None else pairs
    a = np.asarray(rho_fn(wi, wo), np.float64)
    b = np.asarray(rho_fn(wo, wi), np.float64)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = np.where(ok, a, 0.0), np.where(ok, b, 0.0)
    num = np.sqrt(np.sum((a - b) ** 2, axis=0))
    den = np.sqrt(np.sum(((a + b) / 2) ** 2, axis=0))
    with np.errstate(invalid="ignore", divide="ignore"):
        err = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    return float(np.max(err))


@dataclass(frozen=True)
class Report:
    """What :func:`plausibility` found.

    Attributes
    ----------
    max_albedo : the largest directional albedo per channel (r, g, b).
    max_albedo_theta_deg : the incident angle (degrees) of each channel's maximum.
    reciprocity_error : see :func:`reciprocity_error` (None when not checked).
    ok : albedo <= :data:`ALBEDO_TOLERANCE` everywhere, finite, and reciprocity error <=
        :data:`RECIPROCITY_TOLERANCE`.
    messages : one line per problem found (empty when ``ok``).
    albedo_tolerance, reciprocity_tolerance : the tolerances used.
    """

    max_albedo: tuple[float, float, float]
    max_albedo_theta_deg: tuple[float, float, float]
    reciprocity_error: float | None
    ok: bool
    messages: tuple[str, ...] = ()
    albedo_tolerance: float = ALBEDO_TOLERANCE
    reciprocity_tolerance: float = RECIPROCITY_TOLERANCE
    theta_i_deg: tuple[float, ...] = field(default=(), repr=False)

    def to_dict(self) -> dict:
        """JSON-ready dict (non-finite numbers become None)."""
        return {
            "ok": self.ok,
            "max_albedo": [_json_float(v) for v in self.max_albedo],
            "max_albedo_theta_deg": [_json_float(v) for v in self.max_albedo_theta_deg],
            "reciprocity_error": _json_float(self.reciprocity_error),
            "albedo_tolerance": self.albedo_tolerance,
            "reciprocity_tolerance": self.reciprocity_tolerance,
            "theta_i_deg": [_json_float(v) for v in self.theta_i_deg],
            "messages": list(self.messages),
        }


def plausibility(
    subject, params: Mapping | None = None, *, theta_i=None, reciprocity: bool = True,
    reciprocity_limit: float = RECIPROCITY_TOLERANCE,
) -> Report:
    """Energy and reciprocity check of a measured BRDF, a model with parameters, or a callable.

    Parameters
    ----------
    subject : a measured BRDF, a :class:`~brdf_usd.models.Model` or model name (then ``params``
        are its parameters), or a callable ``rho(wi, wo) -> (..., 3)``.
    theta_i : incident angles in radians (default :data:`THETA_I`, 0 to 85 degrees).
    reciprocity : also measure the reciprocity error.
    reciprocity_limit : the reciprocity error above which it fails.
    """
    theta = THETA_I if theta_i is None else np.asarray(theta_i, np.float64).reshape(-1)
    if isinstance(subject, str) or _is_model(subject):
        m = _model(subject)
        p = m.check(params)
        rho_fn = lambda wi, wo: m.evaluate(p, wi, wo)  # noqa: E731
        a = model_albedo(m, p, theta)
    else:
        rho_fn = _as_callable(subject)
        a = albedo(rho_fn, theta)
    finite = np.isfinite(a)
    safe = np.where(finite, a, -np.inf)
    arg = np.argmax(safe, axis=0)
    max_a = safe[arg, np.arange(3)]
    deg = np.round(np.degrees(theta[arg]), 9)
    messages = []
    names = "rgb"
    if not finite.all():
        bad = sorted({round(float(t), 3) for t in np.degrees(theta[~finite.all(axis=1)])})
        messages.append(f"directional albedo is not finite at theta_i = {bad} degrees")
    for c in range(3):
        if max_a[c] > ALBEDO_TOLERANCE:
            messages.append(
                f"directional albedo of channel {names[c]} is {max_a[c]:.4f} at theta_i = "
                f"{deg[c]:g} degrees, above {ALBEDO_TOLERANCE:g}: reflects more energy than "
                "it receives"
            )
    rec = reciprocity_error(rho_fn) if reciprocity else None
    if rec is not None and not rec <= reciprocity_limit:
        messages.append(
            f"reciprocity error {rec:.4f} (relative RMS of rho(wi, wo) - rho(wo, wi)) is above "
            f"{reciprocity_limit:.4g}"
        )
    return Report(
        max_albedo=tuple(float(v) for v in max_a),
        max_albedo_theta_deg=tuple(float(v) for v in deg),
        reciprocity_error=rec,
        ok=not messages,
        messages=tuple(messages),
        reciprocity_tolerance=float(reciprocity_limit),
        theta_i_deg=tuple(float(v) for v in np.round(np.degrees(theta), 9)),
    )


def verdict(measured, source=None, *, source_reciprocity: float | None = None) -> Report:
    """The plausibility verdict of a measured BRDF, on the table itself: the one rule that
    ``usdbrdf edit``, the editor, ``usdbrdf validate`` (files and stages) and the publish gate
    apply.

    - Directional albedo by quadrature (:func:`albedo`, incident angles :data:`THETA_I`) at
      most :data:`ALBEDO_TOLERANCE` in every channel.
    - Reciprocity error (:func:`reciprocity_error`) at most :data:`RECIPROCITY_TOLERANCE`, or
      :data:`RECIPROCITY_GROWTH` times the source's own error where that is larger: an edit
      is judged against the measurement it was made from.

    Parameters
    ----------
    measured : the measured BRDF to judge (an edit's result, or any measured file).
    source : the measurement an edit was made from (None: judged on its own).
    source_reciprocity : the source's reciprocity error, when already known (it is measured
        from ``source`` otherwise).
    """
    if source_reciprocity is None and source is not None:
        source_reciprocity = reciprocity_error(source)
    limit = RECIPROCITY_TOLERANCE
    if source_reciprocity is not None and math.isfinite(source_reciprocity):
        limit = max(limit, RECIPROCITY_GROWTH * float(source_reciprocity))
    return plausibility(measured, reciprocity_limit=limit)


def _json_float(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _is_model(obj) -> bool:
    from .models.base import Model

    return isinstance(obj, Model)


def _model(model):
    """:func:`brdf_usd.models.resolve`, which also knows Lambert by name here."""
    from .models import LAMBERT, resolve

    return LAMBERT if model == LAMBERT.name else resolve(model)


def _as_callable(brdf) -> RhoFn:
    from .measured.base import MeasuredBrdf

    if isinstance(brdf, MeasuredBrdf):
        return brdf.evaluate
    if callable(brdf):
        return brdf
    name = type(brdf).__name__
    raise TypeError(f"expected a measured BRDF or a callable rho(wi, wo), got {name}")
