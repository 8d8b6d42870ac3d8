"""The RGL BRDF (:class:`RglBrdf`): a tensor file seen through the measured-BRDF protocol
(coefficients, their direction pairs, factors and weights) and its reconstruction."""

from __future__ import annotations

import os
from functools import cached_property
from pathlib import Path

import numpy as np

from ...errors import FormatError
from ...files import open_regular
from ..base import MeasuredBrdf
from . import kernel
from .tensor import (
    MAGIC,
    MAX_TABLE_BYTES,
    check_budget,
    check_fields,
    parse_fields,
    write_field,
)
from .warp import HALF_PI, Warp2D, bilinear, elevation, phi2u, theta2u, u2phi, u2theta

#: Luminance from linear RGB as the RGL pipeline computes it (the Y row of the sRGB/Rec.709
#: RGB -> XYZ matrix; reproduces the stored ``luminance`` of all 14 real files to ~1e-6).
LUMINANCE_WEIGHTS = np.array([0.212671, 0.715160, 0.072169])

#: Cached properties of the sampling geometry, which does not depend on the rgb values (shared
#: by ``replace``).
_GEOMETRY = ("vndf", "_geometry", "mask", "factors", "valid", "directions", "weights")
#: Lattice steps per grid step used to measure the solid angle of each sample's cell.
SUBCELLS = 4
#: Samples whose wo grazes the horizon closer than this (cos theta_o) are unmeasured: there
#: rho = c / s is undefined (on the real files: ~30 grazing-incidence samples per file).
COS_MIN = 1e-6
#: Largest incident elevation of a sample direction (just above the horizon).
THETA_I_MAX = HALF_PI - 1e-12


class RglBrdf(MeasuredBrdf):
    """An isotropic RGB RGL tensor file, held as its bytes with array views of its fields."""

    format = "rgl"
    extensions = (".bsdf",)
    def __init__(self, data: bytes, path: str | os.PathLike | None = None):
        """Parse and check a tensor file's bytes; ``path`` (if any) names it in errors."""
        self.path = Path(path) if path is not None else None
        where = str(path) if path is not None else "RGL tensor file"
        data = bytes(data)
        fields = parse_fields(data, where)
        arrays = check_fields(data, fields, where)
        self._data = data
        self._fields = fields
        self.theta_i = arrays["theta_i"].astype(np.float64)
        self.phi_i = arrays["phi_i"].astype(np.float64)
        self.rgb = arrays["rgb"]
        self.luminance = arrays["luminance"]
        self.description = bytes(arrays["description"]).decode("utf-8", "replace")
        self.jacobian = bool(arrays["jacobian"][0])
        #: The NDF table (H, W) over the half-vector square u (float64).
        self.ndf = arrays["ndf"].astype(np.float64)
        #: The projected-area table sigma (H, W) over the incident square (float64).
        self.sigma = arrays["sigma"].astype(np.float64)
        self._vndf_raw = arrays["vndf"]
        self._valid_bits = arrays["valid"]
        self.resolution = self.rgb.shape[-1]

    # -- reading and writing -------------------------------------------------------------

    @classmethod
    def sniff(cls, head: bytes) -> bool:
        return head.startswith(MAGIC)

    @classmethod
    def read(cls, path: str | os.PathLike) -> RglBrdf:
        """Read a tensor file: its header and field table first, then only the bytes its
        fields claim (never more than the file holds, nor than :func:`~.tensor.check_budget`
        allows)."""
        path = Path(path)
        f, size = open_regular(path)  # a FIFO, device or folder is refused before any read
        try:
            with f:
                head = f.read(min(size, MAX_TABLE_BYTES))
                fields = parse_fields(head, str(path), size=size)
                check_budget(fields, str(path))  # from the declared shapes, nothing read yet
                end = max((x.offset + x.nbytes for x in fields.values()), default=len(head))
                data = head[:end] + f.read(max(0, end - len(head)))
        except OSError as exc:
            raise FormatError(f"{path}: cannot read ({exc.strerror})") from None
        if len(data) < end:  # the file shrank while it was read
            raise FormatError(f"{path}: truncated tensor file (read {len(data)} of {end} bytes)")
        return cls(data, path)

    def to_bytes(self) -> bytes:
        return self._data

    # -- geometry of the samples ---------------------------------------------------------

    @cached_property
    def vndf(self) -> Warp2D:
        """The VNDF warp (sample square <-> half-vector square), parameterized by theta_i."""
        return Warp2D(self._vndf_raw[0], self.theta_i)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(n_theta_i, R, R) of the sample grid."""
        return (len(self.theta_i), self.resolution, self.resolution)

    def _grid(self) -> dict[str, np.ndarray]:
        """Per-sample geometry: slice index, half-vector square point u, VNDF pdf, wi, wo, h."""
        return self._geometry

    @cached_property
    def _geometry(self) -> dict[str, np.ndarray]:
        n_t, r = len(self.theta_i), self.resolution
        t_idx, yy, xx = np.meshgrid(np.arange(n_t), np.arange(r), np.arange(r), indexing="ij")
        t_idx, yy, xx = t_idx.ravel(), yy.ravel(), xx.ravel()
        s = np.stack([xx / (r - 1), yy / (r - 1)], axis=-1)
        k, w = self.vndf.weights(np.minimum(self.theta_i[t_idx], THETA_I_MAX))
        u, pdf = self.vndf.sample(s, k, w)
        theta_m, phi_m = u2theta(u[:, 0]), u2phi(u[:, 1])
        h = _spherical(theta_m, phi_m)
        # theta_i = pi/2 (stored as float32, at or just above pi/2) is grazing: place those
        # samples a hair above the horizon, where the reconstruction still reads them
        ti = np.minimum(self.theta_i[t_idx], THETA_I_MAX)
        wi = _spherical(ti, np.zeros_like(ti))
        wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
        return dict(t=t_idx, x=xx, y=yy, s=s, u=u, pdf=pdf, h=h, wi=wi, wo=wo)

    @property
    def incident_slices(self) -> np.ndarray:
        """The ``theta_i`` rows' elevations (T,), as the samples are placed (grazing rows a
        hair above the horizon)."""
        return np.minimum(self.theta_i, THETA_I_MAX)

    def _ndf_at(self, u: np.ndarray) -> np.ndarray:
        return bilinear(self.ndf, u[:, 0], u[:, 1])

    def _sigma_at(self, theta_i: np.ndarray, phi_i: np.ndarray) -> np.ndarray:
        return bilinear(self.sigma, theta2u(theta_i), phi2u(phi_i))

    @cached_property
    def mask(self) -> np.ndarray:
        """(n_theta_i, R, R) bool: the file's ``valid`` mask, unpacked (True = measured).

        The mask is a bit field packed in big-endian bit order over the T x R x R samples (no
        renderer reads it; the RGL pipeline writes it). It marks the samples whose outgoing
        direction was measurable: on the real files it agrees with "wo above the horizon" for
        all but ~1% of the samples (samples on the horizon, and the degenerate phi_h = +-pi
        rows at grazing incidence, which it leaves out). Files of the database use both
        polarities (11 of the 14 set the bit for a measured sample, 3 for an unmeasured one),
        so the polarity is the one that agrees better with that geometry.
        """
        n = int(np.prod(self.shape))
        bits = np.unpackbits(self._valid_bits)[:n].astype(bool)
        above = self._grid()["wo"][:, 2] > 0
        if np.mean(bits == above) < 0.5:
            bits = ~bits
        return bits.reshape(self.shape)

    # -- the coefficient view ------------------------------------------------------------

    @cached_property
    def coefficients(self) -> np.ndarray:
        c = np.moveaxis(self.rgb[0].astype(np.float64), 1, -1).reshape(-1, 3)
        c.flags.writeable = False
        return c

    @cached_property
    def factors(self) -> np.ndarray:
        g = self._grid()
        cos_o = g["wo"][:, 2]
        ti = np.minimum(self.theta_i[g["t"]], THETA_I_MAX)
        if self.jacobian:
            ndf = self._ndf_at(g["u"])
            sigma = self._sigma_at(ti, np.zeros_like(ti))
            with np.errstate(divide="ignore", invalid="ignore"):
                s = cos_o * 4.0 * sigma / ndf
        else:
            s = cos_o.copy()
        s = np.where(np.isfinite(s) & (s > 0) & (cos_o > COS_MIN), s, 0.0)[:, None]
        s.flags.writeable = False
        return s

    @cached_property
    def valid(self) -> np.ndarray:
        ok = self.mask.ravel() & (self.factors[:, 0] > 0)
        v = np.repeat(ok[:, None], 3, axis=1)
        v.flags.writeable = False
        return v

    def _directions(self):
        g = self._grid()
        return g["wi"].copy(), g["wo"].copy()

    def _weights(self):
        # dwi: the ring of incident directions around theta_i[t] (between midpoints of the
        # theta_i grid, phi_i over 2 pi by isotropy). dwo: the solid angle that the node's cell
        # of the sample square (half cells at the edges) covers once warped to outgoing
        # directions, measured on a lattice of SUBCELLS x SUBCELLS spherical quads per grid step
        # (their parts below the horizon left out); cells of unmeasured samples go to the
        # nearest measured one, so the measured samples of one theta_i cover the visible
        # hemisphere (2 pi). This is the integral of the warp's Jacobian 2 pi^2 u_x
        # sin(theta_h) 4 (wi . h) / pdf over the cell without its singularities where the VNDF
        # vanishes; the node rule (Jacobian at the node x cell area) underestimates oblique
        # incidence by up to ~40% on the real files.
        from scipy.ndimage import distance_transform_edt

        th = self.theta_i
        edges = np.concatenate([[0.0], 0.5 * (th[1:] + th[:-1]), [HALF_PI]])
        dwi = 2.0 * np.pi * (np.cos(edges[:-1]) - np.cos(edges[1:]))
        n_t, r = self.shape[:2]
        n = SUBCELLS
        lat = np.arange(n * (r - 1) + 1) / (n * (r - 1))
        sx, sy = np.meshgrid(lat, lat)
        s = np.stack([sx.ravel(), sy.ravel()], axis=-1)
        node = (np.arange(len(lat) - 1) + n // 2) // n
        dwo = np.zeros((n_t, r, r))
        valid = self.valid[:, 0].reshape(self.shape)
        for t in range(n_t):
            theta = np.full(len(s), min(th[t], THETA_I_MAX))
            k, w = self.vndf.weights(theta)
            u, _ = self.vndf.sample(s, k, w)
            h = _spherical(u2theta(u[:, 0]), u2phi(u[:, 1]))
            wi = _spherical(theta, np.zeros_like(theta))
            wo = (2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi).reshape(
                len(lat), len(lat), 3
            )
            # below-horizon corners move onto the horizon: the quads then measure only their
            # part above it (and quads wholly below it measure 0)
            flat = wo * np.array([1.0, 1.0, 0.0])
            with np.errstate(invalid="ignore", divide="ignore"):
                flat /= np.linalg.norm(flat, axis=-1, keepdims=True)
            wo = np.where(wo[..., 2:] > 0, wo, np.nan_to_num(flat))
            a, b, c, d = wo[:-1, :-1], wo[:-1, 1:], wo[1:, 1:], wo[1:, :-1]
            area = _triangle_area(a, b, c) + _triangle_area(a, c, d)
            ok = valid[t][node[:, None], node[None, :]]
            if not ok.any():
                continue
            # each part of the visible hemisphere goes to the nearest measured sample
            _, (iy, ix) = distance_transform_edt(~ok, return_indices=True)
            np.add.at(dwo[t], (node[iy], node[ix]), area)
        return (dwi[:, None, None] * dwo).ravel()

    def replace(self, coefficients: np.ndarray, *, merged: bool = False) -> RglBrdf:
        c = np.asarray(coefficients, np.float64)
        n = len(self)
        if c.shape != (n, 3):
            raise ValueError(f"coefficients must have shape ({n}, 3), got {c.shape}")
        if not np.isfinite(c[self.valid]).all():
            raise ValueError("coefficients must be finite where measured")
        new = np.where(self.valid, c, self.coefficients).astype(np.float32)
        old = np.moveaxis(self.rgb[0], 1, -1).reshape(-1, 3)
        changed = (new != old).any(axis=1)
        rgb = np.moveaxis(new.reshape((*self.shape, 3)), -1, 1)[None]
        lum = self.luminance.reshape(-1).copy()
        lum[changed] = (new[changed].astype(np.float64) @ LUMINANCE_WEIGHTS).astype(np.float32)
        return self.with_samples(rgb, lum.reshape(self.luminance.shape))

    def with_samples(self, rgb: np.ndarray, luminance: np.ndarray) -> RglBrdf:
        """A new file of the same sampling with the ``rgb`` and ``luminance`` fields replaced
        (their stored shapes, float32), measured or not; the geometry is shared."""
        buf = bytearray(self._data)
        write_field(buf, self._fields["rgb"], np.asarray(rgb, np.float32))
        write_field(buf, self._fields["luminance"], np.asarray(luminance, np.float32))
        out = RglBrdf(bytes(buf), path=None)
        # same sampling: share the geometry (warp, directions, factors, mask, weights)
        for name in _GEOMETRY:
            if name in self.__dict__:
                out.__dict__[name] = self.__dict__[name]
        return self._derived(out)

    # -- evaluation ----------------------------------------------------------------------

    def evaluate(self, wi, wo, interpolation: str = "linear") -> np.ndarray:
        """rho(wi, wo) in 1/sr, (..., 3), as Mitsuba 3's ``measured`` BSDF reconstructs it.

        Negative (noise) ``rgb`` values clamp at 0; pairs below the horizon give 0, NaN
        directions NaN. ``"nearest"`` reads the nearest sample (nearest theta_i slice and grid
        node of the sample square) instead of interpolating.
        """
        return self.evaluate_measured(wi, wo, interpolation)[0]

    def evaluate_measured(
        self, wi, wo, interpolation: str = "linear"
    ) -> tuple[np.ndarray, np.ndarray]:
        """(rho (..., 3), measured (...,) bool) in one pass.

        ``measured``: (wi, wo) is above the horizon and its nearest sample is measured (the
        file's ``valid`` mask), i.e. inside the measured domain.
        """
        if interpolation not in ("linear", "nearest"):
            raise ValueError(f"interpolation must be 'linear' or 'nearest', got {interpolation!r}")
        wi = np.asarray(wi, np.float64)
        wo = np.asarray(wo, np.float64)
        shape = np.broadcast_shapes(wi.shape, wo.shape)
        wi = np.broadcast_to(wi, shape).reshape(-1, 3)
        wo = np.broadcast_to(wo, shape).reshape(-1, 3)
        out = np.zeros((wi.shape[0], 3))
        measured = np.zeros(wi.shape[0], bool)
        finite = np.isfinite(wi).all(axis=1) & np.isfinite(wo).all(axis=1)
        with np.errstate(invalid="ignore"):
            above = finite & (wi[:, 2] > 0) & (wo[:, 2] > 0)
        idx = np.flatnonzero(above)
        if idx.size >= kernel.NUMBA_MIN_PAIRS:
            self._kernel_eval(wi, wo, interpolation == "nearest", out, measured)
        elif idx.size:
            value, measured[idx] = self._brdf_cos(wi[idx], wo[idx], interpolation)
            out[idx] = value / wo[idx, 2:3]
        out[np.isnan(wi).any(axis=1) | np.isnan(wo).any(axis=1)] = np.nan
        return out.reshape((*shape[:-1], 3)), measured.reshape(shape[:-1])

    def _kernel_eval(self, wi, wo, nearest: bool, out, measured) -> None:
        """The numba path of :meth:`evaluate_measured` (same formulas, one pass per pair)."""
        from ..._parallel import chunked

        v = self.vndf
        chunked(kernel.compiled(), wi.shape[0],
                wi, wo, self.theta_i, v.data, v.cond, v.marg, v.shape[0], v.shape[1],
                self._rgb64, self.resolution, self.ndf, self.sigma, self.mask.ravel(),
                self.jacobian, nearest, out, measured)

    def _lookup_points(self, wi: np.ndarray, wo: np.ndarray):
        """theta_i, phi_i, the half-vector square point u and the sample position of pairs."""
        h = wi + wo
        h = h / np.linalg.norm(h, axis=-1, keepdims=True)
        theta_i = elevation(wi)
        phi_i = np.arctan2(wi[:, 1], wi[:, 0])
        theta_m = elevation(h)
        phi_m = np.arctan2(h[:, 1], h[:, 0]) - phi_i
        v = phi2u(phi_m)
        u = np.stack([theta2u(theta_m), v - np.floor(v)], axis=-1)
        k, w = self.vndf.weights(theta_i)
        sample, _ = self.vndf.invert(u, k, w)
        return theta_i, phi_i, u, sample, k, w

    def _brdf_cos(self, wi: np.ndarray, wo: np.ndarray, interpolation: str):
        """BRDF * cos(theta_o) (M, 3) and the nearest sample's mask (M,), pairs above horizon."""
        theta_i, phi_i, u, sample, k, w = self._lookup_points(wi, wo)
        grid = self._rgb64  # (T * R * R, 3)
        r = self.resolution
        rr = r * r
        kn = np.where(w >= 0.5, k + 1, k)
        xn = np.clip(np.rint(sample[:, 0] * (r - 1)), 0, r - 1).astype(np.intp)
        yn = np.clip(np.rint(sample[:, 1] * (r - 1)), 0, r - 1).astype(np.intp)
        nearest = kn * rr + yn * r + xn
        measured = self.mask.ravel()[nearest]
        if interpolation == "linear":
            gx = sample[:, 0] * (r - 1)
            gy = sample[:, 1] * (r - 1)
            px = np.clip(np.floor(gx), 0, r - 2).astype(np.intp)
            py = np.clip(np.floor(gy), 0, r - 2).astype(np.intp)
            fx, fy = (gx - px)[:, None], (gy - py)[:, None]
            val = np.zeros((len(k), 3))
            for kk, wk in ((k, 1.0 - w), (k + 1, w)):
                i = kk * rr + py * r + px
                v = (1.0 - fy) * ((1.0 - fx) * grid[i] + fx * grid[i + 1]) + fy * (
                    (1.0 - fx) * grid[i + r] + fx * grid[i + r + 1]
                )
                val += wk[:, None] * v
        else:
            val = grid[nearest]
        val = np.maximum(val, 0.0)
        if self.jacobian:
            val *= (self._ndf_at(u) / (4.0 * self._sigma_at(theta_i, phi_i)))[:, None]
        return val, measured

    @cached_property
    def _rgb64(self) -> np.ndarray:
        g = np.moveaxis(self.rgb[0].astype(np.float64), 1, -1).reshape(-1, 3)
        return np.ascontiguousarray(g)

    def __repr__(self) -> str:
        where = f" from {self.path}" if self.path else ""
        t, r, _ = self.shape
        return f"<RglBrdf {self.description!r} {t}x{r}x{r}{where}>"



def _triangle_area(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Solid angle of spherical triangles with unit-vector corners (Van Oosterom-Strackee)."""
    num = np.abs(np.sum(a * np.cross(b, c), axis=-1))
    den = 1.0 + np.sum(a * b, axis=-1) + np.sum(b * c, axis=-1) + np.sum(c * a, axis=-1)
    return 2.0 * np.arctan2(num, den)


def _spherical(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)

