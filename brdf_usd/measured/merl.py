"""MERL ``.binary`` isotropic BRDF tables (Matusik et al. 2003).

Layout: a header of 3 x int32 (90, 90, 180), then 3 x 1,458,000 little-endian doubles,
channel-major (all R, then G, then B), phi_d fastest. value = raw x scale with scales
(1/1500, 1.15/1500, 1.66/1500); raw < 0 marks an unmeasured bin. Bins (as BRDFRead.cpp):
theta_h bin = floor(sqrt(theta_h / (pi/2)) * 90), theta_d bin = floor(theta_d / (pi/2) * 90),
phi_d folded into [0, pi) by reciprocity, bin = floor(phi_d / pi * 180).

In the coefficient view c = raw, s = 1 / scale, and the sample directions are the bin centres.
"""

from __future__ import annotations

import os
import struct
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..files import open_regular
from ._merl_grid import RES_PD, RES_TD, RES_TH
from .base import MAX_VALUE, MeasuredBrdf, check_range
from .coordinates import fold_phi_d, half_diff_from_directions

SHAPE = (RES_TH, RES_TD, RES_PD)
N_BINS = RES_TH * RES_TD * RES_PD
SCALE = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
HEADER = struct.Struct("<3i")
FILE_SIZE = HEADER.size + 3 * N_BINS * 8
HALF_PI = np.pi / 2


def bin_indices(wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MERL bin indices (theta_h, theta_d, phi_d) of direction pairs, clamped as BRDFRead.cpp."""
    theta_h, _, theta_d, phi_d = half_diff_from_directions(wi, wo)
    return _bins(theta_h, theta_d, fold_phi_d(phi_d))


def _bins(theta_h, theta_d, phi_d):
    with np.errstate(invalid="ignore"):
        ih = np.sqrt(np.clip(theta_h, 0.0, None) / HALF_PI) * RES_TH
        jd = theta_d / HALF_PI * RES_TD
        kp = phi_d / np.pi * RES_PD
    ih = np.clip(np.nan_to_num(ih, nan=0.0), 0, RES_TH - 1).astype(np.intp)
    jd = np.clip(np.nan_to_num(jd, nan=0.0), 0, RES_TD - 1).astype(np.intp)
    kp = np.clip(np.nan_to_num(kp, nan=0.0), 0, RES_PD - 1).astype(np.intp)
    return ih, jd, kp


#: Direction pairs from which a linear lookup runs the numba kernel (``_merl_kernels``), in a
#: process that has loaded numba (an edit, the editor); numpy otherwise, with the same values
#: bit for bit (:meth:`MerlBrdf._trilinear`): loading numba for a lookup would cost a one-shot
#: ``usdbrdf fit`` or ``validate`` most of its time. The kernel reads the table of values
#: (:meth:`MerlBrdf._values`, a pass over all 1.46 million bins, ~30 ms): below
#: :data:`VALUES_MIN` pairs it runs only where that table is built already.
KERNEL_MIN = 4096
VALUES_MIN = 1 << 18
#: The eight corners of a lookup's cell in the kernel's order (dx, dy, dz): their offsets in
#: theta_h and theta_d of the flat index, and in phi_d (which wraps, so it is added apart).
_CORNER_XY = np.array([RES_PD * (dy + RES_TD * dx)
                       for dx in (0, 1) for dy in (0, 1) for _ in (0, 1)], np.intp)[:, None]
_CORNER_Z = np.array([dz for _ in range(4) for dz in (0, 1)], np.intp)[:, None]

def flat_index(ih: np.ndarray, jd: np.ndarray, kp: np.ndarray) -> np.ndarray:
    """Index into one channel's block: phi_d + 180 theta_d + 16200 theta_h."""
    return kp + RES_PD * (jd + RES_TD * ih)


def _centre_axes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bin centres along each axis: theta_h (90,), theta_d (90,), phi_d (180,)."""
    th = ((np.arange(RES_TH) + 0.5) / RES_TH) ** 2 * HALF_PI
    td = (np.arange(RES_TD) + 0.5) / RES_TD * HALF_PI
    pd = (np.arange(RES_PD) + 0.5) / RES_PD * np.pi
    return th, td, pd


def bin_centres() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(theta_h, theta_d, phi_d) at the centre of every bin, flattened in file order."""
    th, td, pd = _centre_axes()
    th, td, pd = np.broadcast_arrays(th[:, None, None], td[None, :, None], pd[None, None, :])
    return th.ravel(), td.ravel(), pd.ravel()


@lru_cache(maxsize=1)
def bin_directions() -> tuple[np.ndarray, np.ndarray]:
    """Direction pairs (wi, wo) (N, 3) at every bin centre, phi_h = 0, read-only; shared by all
    tables (built once, kept in the array cache: :mod:`brdf_usd._array_cache`)."""
    from .._array_cache import constant

    return constant("merl-bin-directions", _bin_directions)


def _bin_directions() -> tuple[np.ndarray, np.ndarray]:
    """Direction pairs (wi, wo) at every bin centre, phi_h = 0.

    :func:`~.coordinates.directions_from_half_diff` of :func:`bin_centres`, bit for bit, built
    from the separable grid: the difference vector d(theta_d, phi_d) on its 90 x 180 grid,
    wi = d rotated by theta_h about y, wo = 2 (wi . h) h - wi with h = (sin th, 0, cos th).
    Written straight into the outputs (3x faster than the general conversion, which makes a
    temporary per step; it is computed once per process, before the first edit).
    """
    th, td, pd = _centre_axes()
    st = np.sin(td)[:, None]
    dx, dy, dz = st * np.cos(pd), st * np.sin(pd), np.cos(td)[:, None]
    c, s = np.cos(th)[:, None, None], np.sin(th)[:, None, None]
    wi = np.empty((*SHAPE, 3))
    wo = np.empty_like(wi)
    # the same operations as wi = (c dx + s dz, dy, -s dx + c dz), wo = 2 (wi . h) h - wi, with
    # one temporary (a one-shot process pays for every fresh page it touches)
    tmp = np.empty(SHAPE)
    wx, wy, wz = wi[..., 0], wi[..., 1], wi[..., 2]
    np.add(np.multiply(c, dx, out=wx), np.multiply(s, dz, out=tmp), out=wx)
    wy[...] = dy
    np.add(np.multiply(-s, dx, out=wz), np.multiply(c, dz, out=tmp), out=wz)
    t = np.multiply(wx, s, out=tmp)  # 2 wi . h (h_y = 0), in the temporary
    t += np.multiply(wz, c, out=wo[..., 1])  # (wo's y row as scratch, written last)
    t *= 2.0
    np.subtract(np.multiply(t, s, out=wo[..., 0]), wx, out=wo[..., 0])
    np.subtract(0.0, wy, out=wo[..., 1])
    np.subtract(np.multiply(t, c, out=wo[..., 2]), wz, out=wo[..., 2])
    return wi.reshape(N_BINS, 3), wo.reshape(N_BINS, 3)


@lru_cache(maxsize=1)
def bin_weights() -> np.ndarray:
    """Solid-angle measure dwi dwo (sr^2) of every bin, integrated exactly over the bin
    (read-only; built once, kept in the array cache)."""
    from .._array_cache import constant

    return constant("merl-bin-weights", lambda: (_bin_weights(),))[0]


def _bin_weights() -> np.ndarray:
    # dwi dwo = 4 cos(td) sin(th) sin(td) dth dph dtd dpd, integrated exactly over each bin;
    # phi_h spans 2 pi (isotropy) and each phi_d bin stands for phi_d and phi_d + pi.
    u = np.arange(RES_TH + 1) / RES_TH
    th_edges = u**2 * HALF_PI
    td_edges = np.arange(RES_TD + 1) / RES_TD * HALF_PI
    w_h = np.cos(th_edges[:-1]) - np.cos(th_edges[1:])
    w_d = 2.0 * (np.sin(td_edges[1:]) ** 2 - np.sin(td_edges[:-1]) ** 2)
    w_p = 2.0 * np.pi / RES_PD
    w = (2.0 * np.pi) * w_h[:, None, None] * w_d[None, :, None] * w_p
    return np.broadcast_to(w, SHAPE).ravel().copy()


class MerlBrdf(MeasuredBrdf):
    """A MERL table held as its raw values, shape (3, 1458000), exactly as on disk."""

    format = "merl"
    extensions = (".binary", ".merl")

    def __init__(self, raw: np.ndarray, path: str | os.PathLike | None = None):
        raw = np.asarray(raw, dtype=np.float64)
        if raw.shape != (3, N_BINS):
            raise FormatError(
                f"{path or 'MERL table'}: raw values must have shape (3, {N_BINS}), got {raw.shape}"
            )
        raw.flags.writeable = False
        self.raw = raw
        self.path = Path(path) if path is not None else None

    @classmethod
    def from_values(cls, rho: np.ndarray, valid: np.ndarray | None = None) -> MerlBrdf:
        """A table from BRDF values at the bin centres, (N, 3) in 1/sr; invalid bins get -1."""
        rho = np.asarray(rho, np.float64).reshape(N_BINS, 3)
        raw = (rho / SCALE).T.copy()
        if valid is not None:
            raw[~np.broadcast_to(np.asarray(valid).reshape(N_BINS, -1), (N_BINS, 3)).T] = -1.0
        return cls(raw)

    # -- reading and writing -------------------------------------------------------------

    @classmethod
    def sniff(cls, head: bytes) -> bool:
        return len(head) >= HEADER.size and HEADER.unpack_from(head) == SHAPE

    @classmethod
    def read(cls, path: str | os.PathLike) -> MerlBrdf:
        path = Path(path)
        f, size = open_regular(path)  # only a regular file; its size from the open file
        try:
            with f:
                head = f.read(HEADER.size)
                if len(head) < HEADER.size:
                    raise FormatError(
                        f"{path}: truncated MERL file ({size} bytes, the header alone is 12)"
                    )
                dims = HEADER.unpack(head)
                if dims != SHAPE:
                    claimed = dims[0] * dims[1] * dims[2] * 3 * 8
                    raise FormatError(
                        f"{path}: MERL header dimensions {dims} (a table of {claimed} bytes); "
                        f"only {SHAPE} is valid"
                    )
                if size != FILE_SIZE:
                    raise FormatError(
                        f"{path}: MERL file is {size} bytes, expected {FILE_SIZE} for {SHAPE}"
                        + (" (truncated)" if size < FILE_SIZE else " (trailing data)")
                    )
                raw = np.fromfile(f, dtype="<f8", count=3 * N_BINS)
        except OSError as exc:
            raise FormatError(f"{path}: cannot read ({exc.strerror})") from None
        if raw.size != 3 * N_BINS:  # the file shrank while it was read
            raise FormatError(f"{path}: truncated MERL file (read {raw.size * 8} of "
                              f"{FILE_SIZE - HEADER.size} table bytes)")
        raw = raw.astype(np.float64, copy=False).reshape(3, N_BINS)
        for channel, name in enumerate("RGB"):  # raw values in 1/sr are raw x scale
            c, s = raw[channel], SCALE[channel]
            # (x -> x s is monotonic: the raw extremes tell, without a scaled copy)
            if not (c.min() * s >= -MAX_VALUE and c.max() * s <= MAX_VALUE):
                check_range(c * s, str(path), f"channel {name} (in 1/sr)")
        return cls(raw, path)

    def to_bytes(self) -> bytearray:
        out = bytearray(FILE_SIZE)  # one copy of the 35 MB table, not two
        HEADER.pack_into(out, 0, *SHAPE)
        np.frombuffer(out, dtype="<f8", offset=HEADER.size).reshape(3, N_BINS)[:] = self.raw
        return out

    # -- the coefficient view ------------------------------------------------------------

    @property
    def coefficients(self) -> np.ndarray:
        return self.raw.T

    @property
    def valid(self) -> np.ndarray:
        v = getattr(self, "_valid_cache", None)
        if v is None:
            v = self.raw.T >= 0.0
            v.flags.writeable = False
            self._valid_cache = v
        return v

    @property
    def factors(self) -> np.ndarray:
        return 1.0 / SCALE

    def _directions(self):
        return bin_directions()

    def _weights(self):
        return bin_weights()


    def replace(self, coefficients: np.ndarray, *, merged: bool = False) -> MerlBrdf:
        c = np.asarray(coefficients, np.float64)
        if c.shape != (N_BINS, 3):
            raise ValueError(f"coefficients must have shape ({N_BINS}, 3), got {c.shape}")
        if merged and c.T.flags.c_contiguous:
            return self._derived(MerlBrdf(c.T))  # adopt the channel-major array as it is
        return self._derived(MerlBrdf(np.where(self.valid.T, c.T, self.raw)))

    def evaluate(self, wi, wo, interpolation: str = "linear") -> np.ndarray:
        wi = np.asarray(wi, np.float64)
        wo = np.asarray(wo, np.float64)
        shape = np.broadcast_shapes(wi.shape, wo.shape)
        wi = np.broadcast_to(wi, shape).reshape(-1, 3)
        wo = np.broadcast_to(wo, shape).reshape(-1, 3)
        theta_h, _, theta_d, phi_d = half_diff_from_directions(wi, wo)
        phi_d = fold_phi_d(phi_d)
        if interpolation == "nearest":
            out = self._rows(flat_index(*_bins(theta_h, theta_d, phi_d)))[:, :3]  # 0: unmeasured
        elif interpolation == "linear":
            out = self._trilinear(theta_h, theta_d, phi_d)
        else:
            raise ValueError(f"interpolation must be 'linear' or 'nearest', got {interpolation!r}")
        above = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        out = np.where(above[:, None] & np.isfinite(out), out, 0.0)
        finite = np.isfinite(wi).all(axis=-1) & np.isfinite(wo).all(axis=-1)
        out[~finite] = np.nan
        return out.reshape((*shape[:-1], 3))

    def _values(self) -> np.ndarray:
        """(N_BINS, 4) rows (r, g, b, measured): the BRDF values in 1/sr, 0 where unmeasured,
        and 1 or 0, sample-major so that a lookup gathers one cache line per bin."""
        v = getattr(self, "_values_cache", None)
        if v is None:
            v = np.empty((N_BINS, 4))
            ok = self.raw >= 0.0
            v[:, :3] = np.where(ok, self.raw * SCALE[:, None], 0.0).T
            v[:, 3] = ok[0]
            self._values_cache = v
        return v

    def _rows(self, idx: np.ndarray) -> np.ndarray:
        """Rows ``idx`` of :meth:`_values`, gathered from the raw table when the whole of it is
        not built: a lookup of a few hundred directions (a preview's sampling lobe, a slice)
        costs the gather, not a pass over all 1.46 million bins."""
        v = getattr(self, "_values_cache", None)
        if v is not None:
            return v[idx]
        raw = self.raw[:, idx]
        ok = raw[0] >= 0.0
        out = np.empty((idx.size, 4))
        out[:, :3] = np.where(raw >= 0.0, raw * SCALE[:, None], 0.0).T
        out[:, 3] = ok
        return out

    def _trilinear(self, theta_h, theta_d, phi_d):
        with np.errstate(invalid="ignore"):
            x = np.sqrt(np.clip(theta_h, 0.0, None) / HALF_PI) * RES_TH - 0.5
            y = theta_d / HALF_PI * RES_TD - 0.5
            z = phi_d / np.pi * RES_PD - 0.5
        x = np.clip(np.nan_to_num(x), 0.0, RES_TH - 1.0)
        y = np.clip(np.nan_to_num(y), 0.0, RES_TD - 1.0)
        z = np.nan_to_num(z)
        n = theta_h.shape[0]
        built = getattr(self, "_values_cache", None) is not None
        if n >= KERNEL_MIN and (built or n >= VALUES_MIN) and "numba" in sys.modules:
            from .._parallel import chunked
            from ._merl_kernels import trilinear

            out = np.empty((n, 3))
            chunked(trilinear, n, self._values(), x, y, z, out)
            return out
        return _trilinear_numpy(self.raw, getattr(self, "_values_cache", None), x, y, z)


def _trilinear_numpy(raw: np.ndarray, values: np.ndarray | None, x: np.ndarray, y: np.ndarray,
                     z: np.ndarray) -> np.ndarray:
    """The lookup of :func:`._merl_kernels.trilinear` in numpy, with the same operations in the
    same order (the same values bit for bit): per corner (dx, dy, dz) the weight
    ``(wx wy) wz``, the values ``raw * scale`` (0 where unmeasured) and the measured flag of
    channel R, summed over the corners in order and divided. The corners are gathered from
    ``raw`` (or from the table of :meth:`MerlBrdf._values` where it is built): a lookup of a
    few hundred directions costs its gathers, not a pass over all 1.46 million bins."""
    n = x.shape[0]
    x0 = np.minimum(np.floor(x).astype(np.intp), RES_TH - 2)
    y0 = np.minimum(np.floor(y).astype(np.intp), RES_TD - 2)
    z0 = np.floor(z).astype(np.intp)
    fx, fy, fz = x - x0, y - y0, z - z0
    # (8, n) flat indices and weights of the corners, in the kernel's order
    idx = np.mod(z0 + _CORNER_Z, RES_PD)
    idx += _CORNER_XY
    idx += RES_PD * (y0 + RES_TD * x0)
    wx, wy, wz = (np.stack([1.0 - f, f]) for f in (fx, fy, fz))
    w = (wx[:, None, :] * wy[None, :, :]).reshape(4, 1, n) * wz[None, :, :]
    w = w.reshape(8, n)
    acc = np.empty((4, n))
    for c in range(3):
        if values is not None:
            v, flag = np.take(values[:, c], idx), (np.take(values[:, 3], idx) if c == 0 else None)
        else:
            r = np.take(raw[c], idx)
            ok = r >= 0.0
            v, flag = np.where(ok, r * SCALE[c], 0.0), (ok.astype(np.float64) if c == 0 else None)
        for row, vals in ((c, v), (3, flag)):
            if vals is None:
                continue
            p = w * vals
            total = p[0] + p[1]
            for k in range(2, 8):
                total += p[k]
            acc[row] = total
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(acc[3] > 0.0, acc[:3] / acc[3], 0.0).T
