"""numba passes of the energy renormalisation (:mod:`brdf_usd.edit.energy`): the node matrix of a
table and the reciprocal scaling, each one pass over the (3, N) channel-major arrays (serial
kernels over ranges of samples; :func:`brdf_usd._parallel.chunked` runs chunks on threads)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .._parallel import chunked
from ._numba import PAR_MIN


@njit(cache=True, nogil=True, error_model="numpy")
def _matrix_range(lo, hi, ji, ti, jo, to, w, s, valid, x, out):
    """out[a, b, ch] += hat_a(theta_i) hat_b(theta_o) W x / s over samples [lo, hi)."""
    per_channel = s.shape[1] == 1
    inv = np.empty(3)
    for ch in range(3):
        inv[ch] = 1.0 / s[ch, 0] if s[ch, 0] > 0.0 else 0.0
    for k in range(lo, hi):
        a, b = ji[k], jo[k]
        u, t = ti[k], to[k]
        wk = w[k]
        w11 = wk * u * t
        w10 = wk * u - w11
        w01 = wk * t - w11
        w00 = wk - w10 - w01 - w11
        for ch in range(3):
            v = x[ch, k]
            if not valid[ch, k] or v != v:
                continue
            if per_channel:
                v *= inv[ch]
            else:
                sk = s[ch, k]
                if not (sk > 0.0):
                    continue
                v /= sk
            out[a, b, ch] += w00 * v
            out[a, b + 1, ch] += w01 * v
            out[a + 1, b, ch] += w10 * v
            out[a + 1, b + 1, ch] += w11 * v


def _matrix_chunk(lo, hi, ji, ti, jo, to, w, s, valid, x, nodes):
    out = np.zeros((nodes, nodes, 3))
    _matrix_range(lo, hi, ji, ti, jo, to, w, s, valid, x, out)
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _scale_range(lo, hi, ji, ti, jo, to, q, valid, x, out):
    """out = x q(theta_i) q(theta_o) where valid, x elsewhere, over samples [lo, hi)."""
    for k in range(lo, hi):
        a, b, u, t = ji[k], jo[k], ti[k], to[k]
        for ch in range(3):
            v = x[ch, k]
            if valid[ch, k]:
                qi = q[a, ch] + u * (q[a + 1, ch] - q[a, ch])
                qo = q[b, ch] + t * (q[b + 1, ch] - q[b, ch])
                v = v * (qi * qo)
            out[ch, k] = v


def matrix(ji, ti, jo, to, w, s, valid, x, nodes: int, parallel: bool) -> np.ndarray:
    """M (nodes, nodes, 3) of ``x`` (3, N) (:meth:`brdf_usd.edit.energy.Renormaliser.matrix`)."""
    if parallel and x.shape[1] >= PAR_MIN:  # per-chunk matrices on the pool, then summed
        return sum(chunked(_matrix_chunk, x.shape[1], ji, ti, jo, to, w, s, valid, x, nodes))
    out = np.zeros((nodes, nodes, 3))
    _matrix_range(0, x.shape[1], ji, ti, jo, to, w, s, valid, x, out)
    return out


def scale(ji, ti, jo, to, q, valid, x, out, parallel: bool) -> np.ndarray:
    """``x q(theta_i) q(theta_o)`` where valid into ``out`` (may be ``x`` itself)."""
    q = np.ascontiguousarray(q, np.float64)
    if parallel and x.shape[1] >= PAR_MIN:
        chunked(_scale_range, x.shape[1], ji, ti, jo, to, q, valid, x, out)
    else:
        _scale_range(0, x.shape[1], ji, ti, jo, to, q, valid, x, out)
    return out
