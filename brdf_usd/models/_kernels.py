"""numba kernels of the lobe models (GGX, Ashikhmin-Shirley, ABC): their evaluation from
per-sample geometry rows (:mod:`._geometry`, numpy: computed once per sampling), the models'
fast path.

A model names its kernel in its spec (``Model.kernel``), one of the kinds below. :func:`model_rho`
evaluates a model at direction pairs from the geometry rows (cached by the direction arrays'
identity), as the albedo quadrature of :mod:`brdf_usd.physics` needs; :func:`lobe_rho` is the
same pass on a measured table's samples (factors, validity). The edit's lobe kernel
(:mod:`brdf_usd.edit._lobe_kernels`) calls the same per-block terms (:func:`_terms`,
:func:`_lobe_rho`) and serves the edit's own evaluations. The formulas are the numpy ones of the
models (the tests check every registered model's kernels against ``Model.evaluate``).

The kind is a compile-time constant: every kernel that evaluates a model is built for one kind
(:class:`~._numba.Specialised`, e.g. ``_RHO_RANGE[kind, per_channel]``), and :func:`_terms`,
inlined there, compiles that model's terms alone; an edit of a GGX fit compiles no
Ashikhmin-Shirley or ABC code.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._array_cache import derived
from .._parallel import chunked
from ._geometry import abc_geometry, as_geometry, ggx_geometry
from ._numba import BLOCK, FAST, PAR_MIN, STEP, Specialised, frozen

# -- the lobe models' terms (GGX, Ashikhmin-Shirley, ABC) --------------------------------------
#
# Both models are, per channel, rho = dif kd + t1 f0 + t2 with per-sample shapes: ``dif`` the
# diffuse shape (geo row 0, independent of the parameters), and t1 = k (1 - w), t2 = k w from the
# specular shape k and the Schlick weight w, recomputed per block at the edited nonlinear
# parameter q. GGX (kind 0): kd = diffuse, f0 = specular, q = alpha^2 = roughness^4, rows
# 1/pi or 0, sin^2 h, cos^2 h, cos_i, cos_o, w, above; with S_v = sqrt(q + (1 - q) cos_v^2),
# G1(v) / (2 cos_v) = 1 / (cos_v + S_v), so D G1(wi) G1(wo) / (4 cos_i cos_o)
# = q / (pi t^2 (cos_i + S_i)(cos_o + S_o)), t = sin^2 h + q cos^2 h: one division, no 1/cos
# at grazing angles and no 1 - cos^2 cancellation for narrow lobes. Ashikhmin-Shirley (kind 1):
# kd = Rd (1 - Rs), f0 = Rs, q = n, rows K1 (the coupled diffuse shape), ln cos_h,
# 1 / (cos_d max(cos_i, cos_o)), w; k = (n + 1) / (8 pi) exp(n ln cos_h) / (cos_d max(...)).
# ABC (kind 2): kd = diffuse, f0 = A, q = (B, C, ior), rows 1/pi or 0, 1 - cos_h,
# G / (pi cos_i cos_o), wi.h; t1 = k = F(wi.h; ior) (1 + B (1 - cos_h))^-C G / (pi cos_i cos_o),
# t2 = 0.

GGX, ASHIKHMIN_SHIRLEY, ABC = 0, 1, 2


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST, **STEP)
def _ggx_terms(lo, hi, geo, q, t1, t2):
    a2 = q[0]
    s2, c2, gci, gco = geo[1, lo:hi], geo[2, lo:hi], geo[3, lo:hi], geo[4, lo:hi]
    gw, above = geo[5, lo:hi], geo[6, lo:hi]
    b = 1.0 - a2
    num = a2 / math.pi
    for i in range(s2.shape[0]):
        ci = gci[i]
        co = gco[i]
        t = s2[i] + a2 * c2[i]
        k = above[i] * num / (t * t * (ci + math.sqrt(a2 + b * ci * ci))
                              * (co + math.sqrt(a2 + b * co * co)))
        w = gw[i]
        t1[i] = k * (1.0 - w)
        t2[i] = k * w


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST, **STEP)
def _as_terms(lo, hi, geo, q, t1, t2):
    n = q[0]
    logch, inv, gw = geo[1, lo:hi], geo[2, lo:hi], geo[3, lo:hi]
    norm = (n + 1.0) / (8.0 * math.pi)
    for i in range(logch.shape[0]):
        k = norm * math.exp(n * logch[i]) * inv[i]
        w = gw[i]
        t1[i] = k * (1.0 - w)
        t2[i] = k * w


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST, **STEP)
def _abc_terms(lo, hi, geo, q, t1, t2):
    b, c, ior = q[0], q[1], q[2]
    omc, gfac, cd = geo[1, lo:hi], geo[2, lo:hi], geo[3, lo:hi]
    e2 = ior * ior - 1.0
    for i in range(omc.shape[0]):
        x = cd[i]
        g = math.sqrt(e2 + x * x)
        a = (g - x) / (g + x)
        r = (x * (g + x) - 1.0) / (x * (g - x) + 1.0)
        f = 0.5 * a * a * (1.0 + r * r)
        if f != f:  # ior = 1 and wi.h = 0: 0/0, no index contrast, no reflection
            f = 0.0
        t1[i] = f * math.exp(-c * math.log1p(b * omc[i])) * gfac[i]
        t2[i] = 0.0


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _terms(kind, lo, hi, geo, q, t1, t2):
    """The terms of model ``kind``; inlined into the kernels built for one kind
    (:class:`~._numba.Specialised`), where ``kind`` is a constant and numba compiles only that
    model's terms."""
    if kind == GGX:
        _ggx_terms(lo, hi, geo, q, t1, t2)
    elif kind == ASHIKHMIN_SHIRLEY:
        _as_terms(lo, hi, geo, q, t1, t2)
    else:
        _abc_terms(lo, hi, geo, q, t1, t2)


@njit(cache=True, nogil=True, error_model="numpy", **STEP)
def _lobe_rho(dif, t1, t2, kdc, f0c, m, rho):
    for i in range(m):
        rho[i] = dif[i] * kdc + t1[i] * f0c + t2[i]


def _rho_range_for(kind, per_channel):
    """The kernel of :func:`lobe_rho` for model ``kind`` and factors one per channel (s (3, 1))
    or one per sample (s (3, N))."""

    @njit(cache=True, nogil=True, error_model="numpy")
    def _rho_range(start, stop, geo, kd, f0, q, s, valid, out):
        """out = max(0, s rho(kd, f0, q)) where ``valid``, 0 elsewhere, over samples
        [start, stop)."""
        t1 = np.empty(BLOCK)
        t2 = np.empty(BLOCK)
        par = np.empty(BLOCK)
        for lo in range(start, stop, BLOCK):
            hi = min(stop, lo + BLOCK)
            m = hi - lo
            _terms(kind, lo, hi, geo, q, t1, t2)
            dif = geo[0, lo:hi]
            for ch in range(3):
                vv, oo = valid[ch, lo:hi], out[ch, lo:hi]
                _lobe_rho(dif, t1, t2, kd[ch], f0[ch], m, par)
                if per_channel:
                    s0 = s[ch, 0]
                    for i in range(m):
                        oo[i] = max(par[i] * s0, 0.0) if vv[i] else 0.0
                else:
                    ss = s[ch, lo:hi]
                    for i in range(m):
                        oo[i] = max(par[i] * ss[i], 0.0) if vv[i] else 0.0

    return _rho_range


_RHO_RANGE = Specialised(_rho_range_for)  # (kind, per_channel) -> kernel


# -- per-sample geometry (numba) -----------------------------------------------------------------
#
_GEOMETRY: dict = {}  # (kind, id(wi), id(wo)) -> (wi, wo, rows): a small cache
_GEOMETRY_SIZE = 4


def shared_geometry(kind: int, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """The kernels' per-sample rows for a sampling, cached by the direction arrays' identity.

    Every MERL table shares one set of bin-centre directions, so the geometry is computed once
    per process and model kind, not once per table: publishing ten tables pays for it once.
    """
    key = (kind, id(wi), id(wo))
    hit = _GEOMETRY.get(key)
    if hit is not None and hit[0] is wi and hit[1] is wo:
        return hit[2]
    # a MERL table's bins are constants of the array cache: so are their rows
    rows, = derived(f"model-geometry-{kind}", (wi, wo),
                    lambda: (_GEOMETRY_BUILDERS[kind](wi, wo),))  # numpy: see ._geometry
    while len(_GEOMETRY) >= _GEOMETRY_SIZE:
        _GEOMETRY.pop(next(iter(_GEOMETRY)), None)
    _GEOMETRY[key] = (wi, wo, rows)
    return rows


def lobe_params(kind: int, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kd, f0, q) of the lobe kernels for checked parameters ``p`` of a model ``kind``."""
    kd = np.asarray(p["diffuse"], np.float64)
    if kind == GGX:
        return kd, np.asarray(p["specular"], np.float64), np.array([p["roughness"] ** 4])
    if kind == ASHIKHMIN_SHIRLEY:
        f0 = np.asarray(p["specular"], np.float64)
        return kd * (1.0 - f0), f0, np.array([p["exponent"]], np.float64)
    q = np.array([p["B"], p["C"], p["ior"]], np.float64)
    return kd, np.asarray(p["A"], np.float64), q


def lobe_rho(kind: int, geo: np.ndarray, p, s: np.ndarray, valid: np.ndarray,
             parallel: bool) -> np.ndarray:
    """s rho(p) (3, N) where ``valid`` (3, N), 0 elsewhere (and below the horizon), floored at 0
    as the full-edit kernels floor it."""
    s, valid = frozen(s), frozen(valid)  # read-only inputs: one specialisation of the kernel
    out = np.empty(valid.shape)
    kd, f0, q = lobe_params(kind, p)
    kernel = _RHO_RANGE[int(kind), s.shape[1] == 1]
    if parallel:
        chunked(kernel, valid.shape[1], geo, kd, f0, q, s, valid, out)
    else:
        kernel(0, valid.shape[1], geo, kd, f0, q, s, valid, out)
    return out


def model_rho(model, params, wi: np.ndarray, wo: np.ndarray) -> np.ndarray | None:
    """rho(params) (3, N) of a lobe model at (N, 3) directions from its kernel; None for a
    model without one.

    The per-sample geometry is cached by the direction arrays' identity
    (:func:`shared_geometry`): evaluating many parameters at the same arrays (the albedo
    quadrature of :mod:`brdf_usd.physics`) costs one pass each.
    """
    kind = _kind(model)
    if kind is None:
        return None
    n = wi.shape[0]
    return lobe_rho(kind, shared_geometry(kind, wi, wo), model.check(params),
                    np.ones((3, 1)), np.ones((3, n), bool), n >= PAR_MIN)


#: The lobe kernel of each model spec's ``kernel`` name (:class:`~brdf_usd.models.base.Model`).
_KINDS = {"ggx": GGX, "ashikhmin_shirley": ASHIKHMIN_SHIRLEY, "abc": ABC}


def _kind(model) -> int | None:
    return _KINDS.get(model.kernel)


#: kind -> the builder of its rows (numpy, :mod:`._geometry`).
_GEOMETRY_BUILDERS = {GGX: ggx_geometry, ASHIKHMIN_SHIRLEY: as_geometry, ABC: abc_geometry}
