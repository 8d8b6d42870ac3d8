"""numba kernel of the MERL texture data (imported by :func:`.previews.table_texels`)."""

from __future__ import annotations

from numba import njit


@njit(cache=True, nogil=True)
def fill_texels(raw, scale, out):
    """out (N, 4) float32 = (rho m, m) from the raw (3, N) table, m = red channel measured.

    rho = raw * scale in 1/sr where that channel is measured (raw >= 0), else 0; the products
    are computed in float64 and rounded once, as numpy's ``(raw * scale).astype(float32)``.
    One pass, sample by sample (numpy needed four temporaries and a strided copy: 50-100 ms).
    """
    for i in range(raw.shape[1]):
        m = raw[0, i] >= 0.0
        for ch in range(3):
            v = raw[ch, i]
            out[i, ch] = v * scale[ch] if m and v >= 0.0 else 0.0
        out[i, 3] = 1.0 if m else 0.0
