"""The numba pass of the energy renormalisation (:mod:`brdf_usd.edit.energy`): the reciprocal
scaling, one pass over the (3, N) channel-major arrays (a serial kernel over ranges of samples;
:func:`brdf_usd._parallel.chunked` runs chunks of it on threads)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .._parallel import chunked
from ..models._numba import PAR_MIN, STEP

HALF_PI = 0.5 * np.pi


@njit(cache=True, nogil=True, error_model="numpy")
def _scale_range(lo, hi, ji, ti, jo, to, jh, th, k, valid, x, out):
    """out = x q(theta_i) q(theta_o) p(theta_h) where valid and x > 0, x elsewhere, over
    [lo, hi); ``k`` the factor table, q its first half, p its second."""
    n = k.shape[0] // 2
    for i in range(lo, hi):
        a, b, c = ji[i], jo[i], jh[i]
        u, t, v = ti[i], to[i], th[i]
        for ch in range(3):
            y = x[ch, i]
            if valid[ch, i] and y > 0.0:  # noise below zero keeps its value
                qi = k[a, ch] + u * (k[a + 1, ch] - k[a, ch])
                qo = k[b, ch] + t * (k[b + 1, ch] - k[b, ch])
                ph = k[n + c, ch] + v * (k[n + c + 1, ch] - k[n + c, ch])
                y = y * (qi * qo * ph)
            out[ch, i] = y


def scale(ji, ti, jo, to, jh, th, k, valid, x, out, parallel: bool) -> np.ndarray:
    """``x q(theta_i) q(theta_o) p(theta_h)`` where valid into ``out`` (may be ``x`` itself)."""
    k = np.ascontiguousarray(k, np.float64)
    if parallel and x.shape[1] >= PAR_MIN:
        chunked(_scale_range, x.shape[1], ji, ti, jo, to, jh, th, k, valid, x, out)
    else:
        _scale_range(0, x.shape[1], ji, ti, jo, to, jh, th, k, valid, x, out)
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def node_sums(ji, ti, jo, to, jh, th, x, out):
    """out[ch, a, b, c] += x[ch, k] times the hat weights of sample k's theta_i, theta_o and
    theta_h nodes (:func:`brdf_usd.edit.energy.node_tensor`), one pass."""
    for k in range(x.shape[1]):
        a, b, c = ji[k], jo[k], jh[k]
        u, v, w = ti[k], to[k], th[k]
        for da in range(2):
            wa = u if da else 1.0 - u
            for db in range(2):
                wb = wa * (v if db else 1.0 - v)
                for dc in range(2):
                    wc = wb * (w if dc else 1.0 - w)
                    for ch in range(3):
                        out[ch, a + da, b + db, c + dc] += x[ch, k] * wc


@njit(cache=True, nogil=True, error_model="numpy", **STEP)
def _node(cos_t, scale, nodes, j, t, k):
    c = min(max(cos_t, 0.0), 1.0)
    x = np.arccos(c) * scale
    jj = int(np.floor(x))  # clipped to [0, nodes - 2] by comparisons: numba compiles
    if jj < 0:  # min and max of ints as a separate overload (a tenth of this kernel's compile)
        jj = 0
    if jj > nodes - 2:
        jj = nodes - 2
    j[k] = jj
    t[k] = x - jj


@njit(cache=True, nogil=True, error_model="numpy")
def _hats_range(lo, hi, wi, wo, nodes, ji, ti, jo, to, jh, th):
    scale = (nodes - 1) / HALF_PI
    for k in range(lo, hi):
        _node(wi[k, 2], scale, nodes, ji, ti, k)
        _node(wo[k, 2], scale, nodes, jo, to, k)
        h0, h1, h2 = wi[k, 0] + wo[k, 0], wi[k, 1] + wo[k, 1], wi[k, 2] + wo[k, 2]
        n2 = h0 * h0 + h1 * h1 + h2 * h2
        _node(h2 / np.sqrt(n2) if n2 > 0.0 else 1.0, scale, nodes, jh, th, k)


def hats(wi, wo, nodes: int, parallel: bool):
    """The hat positions (j int32, t) of theta_i, theta_o and theta_h of every pair, one pass
    (as :func:`brdf_usd.edit.energy.sample_nodes`)."""
    wi = np.ascontiguousarray(wi, np.float64)
    wo = np.ascontiguousarray(wo, np.float64)
    n = wi.shape[0]
    out = [np.empty(n, np.int32) if i % 2 == 0 else np.empty(n) for i in range(6)]
    if parallel and n >= PAR_MIN:
        chunked(_hats_range, n, wi, wo, nodes, *out)
    else:
        _hats_range(0, n, wi, wo, nodes, *out)
    return (out[0], out[1]), (out[2], out[3]), (out[4], out[5])
