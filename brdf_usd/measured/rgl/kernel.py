"""The numba kernel of :meth:`RglBrdf.evaluate_measured <brdf_usd.measured.rgl.RglBrdf>`
(the same formulas as its numpy path, one pass per pair; compiled on first use). Serial over a
range of pairs: :func:`brdf_usd._parallel.chunked` runs the chunks on threads."""

from __future__ import annotations

import numpy as np

#: Pair count from which :meth:`RglBrdf.evaluate_measured` uses the numba kernel.
NUMBA_MIN_PAIRS = 20000
_KERNEL: list = []


def compiled():
    """The compiled evaluation kernel (compiled on the first call)."""
    if not _KERNEL:
        import numba

        g = globals()
        g["_lerp_lookup"] = numba.njit(cache=True, nogil=True)(_lerp_lookup)
        g["_bilinear_at"] = numba.njit(cache=True, nogil=True)(_bilinear_at)
        _KERNEL.append(numba.njit(cache=True, nogil=True)(_evaluate_pairs))
    return _KERNEL[0]


def _lerp_lookup(table, k, w, i):
    return (1.0 - w) * table[k, i] + w * table[k + 1, i]


def _bilinear_at(grid, h, w, x, y):
    gx = x * (w - 1)
    gy = y * (h - 1)
    px = int(min(max(np.floor(gx), 0.0), w - 2.0))
    py = int(min(max(np.floor(gy), 0.0), h - 2.0))
    fx = gx - px
    fy = gy - py
    i = py * w + px
    return (1.0 - fy) * ((1.0 - fx) * grid[i] + fx * grid[i + 1]) + fy * (
        (1.0 - fx) * grid[i + w] + fx * grid[i + w + 1]
    )


def _evaluate_pairs(start, stop, wi, wo, thetas, data, cond, marg, h, wd, rgb, r, ndf, sigma, mask,
                    jacobian, nearest, out, measured):  # pragma: no cover - compiled by numba
    """rho and the measured flag per pair, as RglBrdf._brdf_cos / evaluate_measured."""
    n_t = thetas.shape[0]
    rr = r * r
    ndf_h, ndf_w = ndf.shape
    sig_h, sig_w = sigma.shape
    ndf_flat = ndf.ravel()
    sig_flat = sigma.ravel()
    for j in range(start, stop):
        ax, ay, az = wi[j, 0], wi[j, 1], wi[j, 2]
        bx, by, bz = wo[j, 0], wo[j, 1], wo[j, 2]
        ok = (np.isfinite(ax) and np.isfinite(ay) and np.isfinite(az) and np.isfinite(bx)
              and np.isfinite(by) and np.isfinite(bz) and az > 0.0 and bz > 0.0)
        if not ok:
            for c in range(3):
                out[j, c] = 0.0
            measured[j] = False
            continue
        hx, hy, hz = ax + bx, ay + by, az + bz
        norm = np.sqrt(hx * hx + hy * hy + hz * hz)
        hx, hy, hz = hx / norm, hy / norm, hz / norm
        theta_i = 2.0 * np.arcsin(min(0.5 * np.sqrt(ax * ax + ay * ay + (az - 1.0) ** 2), 1.0))
        phi_i = np.arctan2(ay, ax)
        theta_m = 2.0 * np.arcsin(min(0.5 * np.sqrt(hx * hx + hy * hy + (hz - 1.0) ** 2), 1.0))
        phi_m = np.arctan2(hy, hx) - phi_i
        ux = np.sqrt(max(theta_m, 0.0) / (np.pi / 2))
        v = (phi_m + np.pi) / (2.0 * np.pi)
        uy = v - np.floor(v)
        # theta_i interval and weight
        k = 0
        for q in range(n_t):
            if thetas[q] <= theta_i:
                k = q
        k = min(k, n_t - 2)
        w = (theta_i - thetas[k]) / (thetas[k + 1] - thetas[k])
        w = min(max(w, 0.0), 1.0)
        # invert the VNDF warp
        x = ux * (wd - 1)
        y = uy * (h - 1)
        px = int(min(max(np.floor(x), 0.0), wd - 2.0))
        py = int(min(max(np.floor(y), 0.0), h - 2.0))
        fx = x - px
        fy = y - py
        i = py * wd + px
        v00 = _lerp_lookup(data, k, w, i)
        v10 = _lerp_lookup(data, k, w, i + 1)
        v01 = _lerp_lookup(data, k, w, i + wd)
        v11 = _lerp_lookup(data, k, w, i + wd + 1)
        c0 = (1.0 - fy) * v00 + fy * v01
        c1 = (1.0 - fy) * v10 + fy * v11
        sx = fx * (c0 + 0.5 * fx * (c1 - c0))
        sx += (1.0 - fy) * _lerp_lookup(cond, k, w, i) + fy * _lerp_lookup(cond, k, w, i + wd)
        last = py * wd + wd - 1
        r0 = _lerp_lookup(cond, k, w, last)
        r1 = _lerp_lookup(cond, k, w, last + wd)
        row = (1.0 - fy) * r0 + fy * r1
        sx = sx / row if row > 0.0 else 0.0
        sy = fy * (r0 + 0.5 * fy * (r1 - r0))
        sy += (1.0 - w) * marg[k, py] + w * marg[k + 1, py]
        # nearest sample and its mask
        kn = k + 1 if w >= 0.5 else k
        xn = int(min(max(np.rint(sx * (r - 1)), 0.0), r - 1.0))
        yn = int(min(max(np.rint(sy * (r - 1)), 0.0), r - 1.0))
        nearest_i = kn * rr + yn * r + xn
        measured[j] = mask[nearest_i]
        # rgb at the sample position, linear in theta_i, clamped at 0
        scale = 1.0
        if jacobian:
            ndf_v = _bilinear_at(ndf_flat, ndf_h, ndf_w, ux, uy)
            tu = np.sqrt(max(theta_i, 0.0) / (np.pi / 2))
            pu = (phi_i + np.pi) / (2.0 * np.pi)
            scale = ndf_v / (4.0 * _bilinear_at(sig_flat, sig_h, sig_w, tu, pu))
        scale /= bz
        if nearest:
            for c in range(3):
                out[j, c] = max(rgb[nearest_i, c], 0.0) * scale
            continue
        gx = sx * (r - 1)
        gy = sy * (r - 1)
        qx = int(min(max(np.floor(gx), 0.0), r - 2.0))
        qy = int(min(max(np.floor(gy), 0.0), r - 2.0))
        ex = gx - qx
        ey = gy - qy
        i0 = k * rr + qy * r + qx
        i1 = i0 + rr
        for c in range(3):
            a = (1.0 - ey) * ((1.0 - ex) * rgb[i0, c] + ex * rgb[i0 + 1, c]) + ey * (
                (1.0 - ex) * rgb[i0 + r, c] + ex * rgb[i0 + r + 1, c])
            b = (1.0 - ey) * ((1.0 - ex) * rgb[i1, c] + ex * rgb[i1 + 1, c]) + ey * (
                (1.0 - ex) * rgb[i1 + r, c] + ex * rgb[i1 + r + 1, c])
            out[j, c] = max((1.0 - w) * a + w * b, 0.0) * scale
