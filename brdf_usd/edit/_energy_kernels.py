"""The numba pass of the energy renormalisation (:mod:`brdf_usd.edit.energy`): the reciprocal
scaling, one pass over the (3, N) channel-major arrays (a serial kernel over ranges of samples;
:func:`brdf_usd._parallel.chunked` runs chunks of it on threads)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .._parallel import chunked
from ..models._numba import PAR_MIN


@njit(cache=True, nogil=True, error_model="numpy")
def _scale_range(lo, hi, ji, ti, jo, to, q, valid, x, out):
    """out = x q(theta_i) q(theta_o) where valid and x > 0, x elsewhere, over [lo, hi)."""
    for k in range(lo, hi):
        a, b, u, t = ji[k], jo[k], ti[k], to[k]
        for ch in range(3):
            v = x[ch, k]
            if valid[ch, k] and v > 0.0:  # noise below zero keeps its value
                qi = q[a, ch] + u * (q[a + 1, ch] - q[a, ch])
                qo = q[b, ch] + t * (q[b + 1, ch] - q[b, ch])
                v = v * (qi * qo)
            out[ch, k] = v


def scale(ji, ti, jo, to, q, valid, x, out, parallel: bool) -> np.ndarray:
    """``x q(theta_i) q(theta_o)`` where valid into ``out`` (may be ``x`` itself)."""
    q = np.ascontiguousarray(q, np.float64)
    if parallel and x.shape[1] >= PAR_MIN:
        chunked(_scale_range, x.shape[1], ji, ti, jo, to, q, valid, x, out)
    else:
        _scale_range(0, x.shape[1], ji, ti, jo, to, q, valid, x, out)
    return out
