"""numba kernel of the MERL table's trilinear lookup (loaded on first use by
:meth:`brdf_usd.measured.merl.MerlBrdf.evaluate`): the same weights as the numpy formula it
replaced, fused into one pass per direction pair (the eight gathers of a lookup were 95% of an
albedo quadrature's time)."""

from __future__ import annotations

import math

from numba import njit

from ._merl_grid import RES_PD, RES_TD, RES_TH


@njit(cache=True, nogil=True)
def trilinear(start, stop, values, x, y, z, out):
    """out[i] for i in [start, stop) = the weighted mean of the measured ones among the eight
    bins around the continuous bin coordinates (x, y, z)[i] (x, y clipped to the table, z
    periodic), 0 where none is measured; ``values`` (N_BINS, 4) rows (r, g, b, measured) as
    ``MerlBrdf._values``. Serial: :func:`brdf_usd._parallel.chunked` runs chunks on threads."""
    for i in range(start, stop):
        x0 = min(math.floor(x[i]), RES_TH - 2)
        y0 = min(math.floor(y[i]), RES_TD - 2)
        z0 = math.floor(z[i])
        fx = x[i] - x0
        fy = y[i] - y0
        fz = z[i] - z0
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for dx in range(2):
            wx = fx if dx else 1.0 - fx
            for dy in range(2):
                wy = fy if dy else 1.0 - fy
                for dz in range(2):
                    w = wx * wy * (fz if dz else 1.0 - fz)
                    k = (z0 + dz) % RES_PD + RES_PD * ((y0 + dy) + RES_TD * (x0 + dx))
                    a0 += w * values[k, 0]
                    a1 += w * values[k, 1]
                    a2 += w * values[k, 2]
                    a3 += w * values[k, 3]
        if a3 > 0.0:
            out[i, 0] = a0 / a3
            out[i, 1] = a1 / a3
            out[i, 2] = a2 / a3
        else:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = 0.0
