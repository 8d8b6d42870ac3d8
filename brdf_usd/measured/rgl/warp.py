"""The warps of RGL files: Mitsuba's ``Marginal2D`` (vectorized) and the maps between angles
and the unit square (u = (sqrt(theta / (pi/2)), (phi + pi) / (2 pi)))."""

from __future__ import annotations

import numpy as np

HALF_PI = np.pi / 2


def param_weights(values: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Interval index k and weight w of ``p`` on the grid ``values`` (linear interpolation).

    k is the largest index with values[k] <= p, clamped to [0, n - 2]; w = (p - v_k) /
    (v_{k+1} - v_k) clamped to [0, 1]. A grid of one value gives k = 0, w = 0.
    """
    p = np.asarray(p, np.float64)
    n = len(values)
    if n == 1:
        return np.zeros(p.shape, np.intp), np.zeros(p.shape)
    k = np.clip(np.searchsorted(values, p, side="right") - 1, 0, n - 2)
    v0, v1 = values[k], values[k + 1]
    with np.errstate(invalid="ignore"):
        w = np.clip((p - v0) / (v1 - v0), 0.0, 1.0)
    return k, np.nan_to_num(w)


def _solve_linear_cdf(r0: np.ndarray, r1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """t in [0, 1] with r0 t + (r1 - r0) t^2 / 2 = s (inverse CDF of a linear density)."""
    disc = np.sqrt(np.maximum(r0 * r0 + 2.0 * (r1 - r0) * s, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = 2.0 * s / (r0 + disc)
    return np.clip(np.nan_to_num(t, nan=0.0, posinf=1.0), 0.0, 1.0)


class Warp2D:
    """Piecewise-bilinear 2D distribution on [0, 1]^2 per slice, linear in a slice parameter.

    The vectorized counterpart of Mitsuba's ``Marginal2D`` with one varying parameter: each
    slice (H, W) is normalized to integrate to 1, with a conditional CDF along x per row and a
    marginal CDF over rows; a parameter between two slices blends their densities and CDFs.
    """

    def __init__(self, density: np.ndarray, params: np.ndarray):
        d = np.asarray(density, np.float64)
        if d.ndim != 3:
            raise ValueError("density must be (slices, H, W)")
        if d.shape[0] == 1:  # one slice: duplicate it so that k + 1 is always valid
            d = np.concatenate([d, d])
        self.params = np.asarray(params, np.float64)
        s, h, w = d.shape
        self.shape = (h, w)
        cond = np.zeros_like(d)
        cond[..., 1:] = np.cumsum(0.5 * (d[..., :-1] + d[..., 1:]), axis=-1)
        rows = cond[..., -1]
        marg = np.zeros((s, h))
        marg[:, 1:] = np.cumsum(0.5 * (rows[:, :-1] + rows[:, 1:]), axis=-1)
        total = marg[:, -1]
        with np.errstate(divide="ignore"):
            norm = np.where(total > 0, 1.0 / total, 0.0)
        self.total = total
        self.data = (d * norm[:, None, None]).reshape(s, -1)
        self.cond = (cond * norm[:, None, None]).reshape(s, -1)
        self.marg = marg * norm[:, None]

    def weights(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return param_weights(self.params, p)

    @staticmethod
    def _lookup(table, k, w, idx):
        return (1.0 - w) * table[k, idx] + w * table[k + 1, idx]

    def invert(self, u: np.ndarray, k: np.ndarray, w: np.ndarray):
        """Sample positions (M, 2) of points ``u`` (M, 2) and the density of u there (M,)."""
        h, wd = self.shape
        x = u[:, 0] * (wd - 1)
        y = u[:, 1] * (h - 1)
        px = np.clip(np.floor(x), 0, wd - 2).astype(np.intp)
        py = np.clip(np.floor(y), 0, h - 2).astype(np.intp)
        fx, fy = x - px, y - py
        i = py * wd + px
        lk = self._lookup
        v00, v10 = lk(self.data, k, w, i), lk(self.data, k, w, i + 1)
        v01, v11 = lk(self.data, k, w, i + wd), lk(self.data, k, w, i + wd + 1)
        c0 = (1.0 - fy) * v00 + fy * v01
        c1 = (1.0 - fy) * v10 + fy * v11
        pdf = (1.0 - fx) * c0 + fx * c1
        sx = fx * (c0 + 0.5 * fx * (c1 - c0))
        sx += (1.0 - fy) * lk(self.cond, k, w, i) + fy * lk(self.cond, k, w, i + wd)
        last = py * wd + wd - 1
        r0, r1 = lk(self.cond, k, w, last), lk(self.cond, k, w, last + wd)
        row = (1.0 - fy) * r0 + fy * r1
        with np.errstate(invalid="ignore", divide="ignore"):
            sx = np.where(row > 0, sx / row, 0.0)
        sy = fy * (r0 + 0.5 * fy * (r1 - r0))
        sy += (1.0 - w) * self.marg[k, py] + w * self.marg[k + 1, py]
        return np.stack([sx, sy], axis=-1), pdf * ((wd - 1) * (h - 1))

    def sample(self, s: np.ndarray, k: np.ndarray, w: np.ndarray):
        """Points u (M, 2) of sample positions ``s`` (M, 2) and the density of u there (M,)."""
        h, wd = self.shape
        lk = self._lookup
        sy = s[:, 1]

        def marg(i):
            return (1.0 - w) * self.marg[k, i] + w * self.marg[k + 1, i]

        row = find_interval(h, len(sy), lambda i: marg(i) < sy)
        sy = sy - marg(row)
        base = row * wd
        r0, r1 = lk(self.cond, k, w, base + wd - 1), lk(self.cond, k, w, base + 2 * wd - 1)
        t = _solve_linear_cdf(r0, r1, sy)
        sx = s[:, 0] * ((1.0 - t) * r0 + t * r1)

        def cdf(i):
            lo, hi = lk(self.cond, k, w, base + i), lk(self.cond, k, w, base + wd + i)
            return (1.0 - t) * lo + t * hi

        col = find_interval(wd, len(sx), lambda i: cdf(i) < sx)
        sx = sx - cdf(col)
        i = base + col
        v00, v10 = lk(self.data, k, w, i), lk(self.data, k, w, i + 1)
        v01, v11 = lk(self.data, k, w, i + wd), lk(self.data, k, w, i + wd + 1)
        c0 = (1.0 - t) * v00 + t * v01
        c1 = (1.0 - t) * v10 + t * v11
        fx = _solve_linear_cdf(c0, c1, sx)
        u = np.stack([(col + fx) / (wd - 1), (row + t) / (h - 1)], axis=-1)
        return u, ((1.0 - fx) * c0 + fx * c1) * ((wd - 1) * (h - 1))


def find_interval(size: int, count: int, pred) -> np.ndarray:
    """Vectorized binary search: per element, the largest i in [0, size - 2] with ``pred(i)``.

    ``pred`` maps an index array (count,) to bools and must be monotone (true, then false) in
    i; where it is false everywhere the result is 0 (as Mitsuba's ``find_interval``).
    """
    first = np.ones(count, np.intp)
    n = np.full(count, size - 2, np.intp)
    while (n > 0).any():
        half = n >> 1
        middle = first + half
        p = pred(middle) & (n > 0)
        first = np.where(p, middle + 1, first)
        n = np.where(p, n - (half + 1), half)
    return np.clip(first - 1, 0, size - 2)


def bilinear(grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``grid`` (..., H, W) whose nodes sit at (i / (W-1), j / (H-1)).

    ``x``, ``y`` (M,) in [0, 1]; returns (..., M).
    """
    h, w = grid.shape[-2:]
    gx = x * (w - 1)
    gy = y * (h - 1)
    px = np.clip(np.floor(gx), 0, w - 2).astype(np.intp)
    py = np.clip(np.floor(gy), 0, h - 2).astype(np.intp)
    fx, fy = gx - px, gy - py
    flat = grid.reshape((*grid.shape[:-2], h * w))
    i = py * w + px
    return (1.0 - fy) * ((1.0 - fx) * flat[..., i] + fx * flat[..., i + 1]) + fy * (
        (1.0 - fx) * flat[..., i + w] + fx * flat[..., i + w + 1]
    )


def elevation(d: np.ndarray) -> np.ndarray:
    """Polar angle of unit vectors (..., 3), stable near the pole (as Mitsuba computes it)."""
    dist = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (d[..., 2] - 1.0) ** 2)
    return 2.0 * np.arcsin(np.clip(0.5 * dist, 0.0, 1.0))


def theta2u(theta):
    return np.sqrt(np.maximum(theta, 0.0) / HALF_PI)


def u2theta(u):
    return np.square(u) * HALF_PI


def phi2u(phi):
    return (phi + np.pi) / (2.0 * np.pi)


def u2phi(u):
    return (2.0 * u - 1.0) * np.pi
