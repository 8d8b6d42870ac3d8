"""The numba passes of the energy renormalisation (:mod:`brdf_usd.edit.energy`): the reciprocal
scaling, one pass over the (3, N) channel-major arrays (a serial kernel over ranges of samples;
:func:`brdf_usd._parallel.chunked` runs chunks of it on threads), and the sums onto the nodes.
The samples' hat positions are numpy's (:func:`~brdf_usd.edit.energy.sample_nodes`): constants
of a sampling, they are not worth a kernel's compile."""

from __future__ import annotations

import numpy as np
from numba import njit

from .._parallel import chunked
from ..models._numba import PAR_MIN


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
