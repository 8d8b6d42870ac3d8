"""RGL tensor-file ``.bsdf`` measurements (Dupuy & Jakob 2018, "An Adaptive Parameterization
for Efficient Material Acquisition and Rendering").

File layout (``tensor_file`` v1.0, little-endian): the magic ``b"tensor_file\\0"``, the version
bytes ``1 0``, a uint32 field count, then per field: uint16 name length, the name, uint16 ndim,
uint8 dtype code (1 uint8 ... 10 float32, 11 float64), uint64 data offset, ndim x uint64 shape.
Field data follows, each field aligned to 8 bytes. An isotropic RGB file holds ``theta_i``
(T incident elevations), ``phi_i`` (1), ``ndf`` and ``sigma`` (2 x 128), ``vndf`` (1 x T x 128 x
128), ``luminance`` (1 x T x R x R), ``rgb`` (1 x T x 3 x R x R), ``jacobian`` (1), ``valid``
(a packed bit mask over the T x R x R samples) and ``description``.

Reconstruction, as Mitsuba 3's ``measured`` BSDF and the ``powitacq`` reference code evaluate it:
rotate (wi, wo) about the normal so that phi_i = 0 (isotropy), map the half vector h to the unit
square u = (sqrt(theta_h / (pi/2)), (phi_h + pi) / (2 pi)), invert the VNDF warp (a
piecewise-bilinear 2D distribution, linear in theta_i) to find the sample position, interpolate
``rgb`` there (bilinear, linear in theta_i), clamp at 0, and scale by ndf(h) / (4 sigma(wi)): that
is BRDF * cos(theta_o); dividing by cos(theta_o) gives rho.

In the coefficient view c = an ``rgb`` sample (N = T R^2 samples, k = (t R + y) R + x), the
sample's direction pair is (wi from theta_i[t] at phi_i = 0, wo = reflect(wi, h)) with h the
forward VNDF warp of its grid position (x, y) / (R - 1), and s = cos(theta_o) 4 sigma(wi) / ndf(h).
A sample is measured where the file's ``valid`` bit mask says so (it marks the samples whose wo
is above the horizon) and wo is above the horizon; its weight is the solid angle dwi dwo of the
part of the (theta_i ring) x (visible hemisphere) that it stands for.

The writer keeps the source bytes and rewrites only the ``rgb`` and ``luminance`` payloads, so an
unedited file is written back byte for byte.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError, choices
from ..files import open_regular
from .base import MeasuredBrdf

MAGIC = b"tensor_file\0"
VERSION = (1, 0)
HEADER = struct.Struct("<12s2BI")
FIELD_HEAD = struct.Struct("<HBQ")

#: dtype codes of the tensor file (Mitsuba's ``Struct::Type``).
DTYPES: dict[int, np.dtype] = {
    1: np.dtype("u1"),
    2: np.dtype("i1"),
    3: np.dtype("<u2"),
    4: np.dtype("<i2"),
    5: np.dtype("<u4"),
    6: np.dtype("<i4"),
    7: np.dtype("<u8"),
    8: np.dtype("<i8"),
    9: np.dtype("<f2"),
    10: np.dtype("<f4"),
    11: np.dtype("<f8"),
}
DTYPE_NAMES = {1: "uint8", 2: "int8", 3: "uint16", 4: "int16", 5: "uint32", 6: "int32",
               7: "uint64", 8: "int64", 9: "float16", 10: "float32", 11: "float64"}

#: Sanity bounds on a field table, checked before anything is allocated.
MAX_FIELDS = 256
MAX_NDIM = 8
#: Largest file read (the real files are under 1 MB).
MAX_FILE_BYTES = 1 << 30
#: Bytes read first for the header and field table (the real tables are ~400 bytes); the rest
#: is read only as far as the fields that table declares.
MAX_TABLE_BYTES = 1 << 16

#: Luminance from linear RGB as the RGL pipeline computes it (the Y row of the sRGB/Rec.709
#: RGB -> XYZ matrix; reproduces the stored ``luminance`` of all 14 real files to ~1e-6).
LUMINANCE_WEIGHTS = np.array([0.212671, 0.715160, 0.072169])

HALF_PI = np.pi / 2
#: Cached per-sample geometry that does not depend on the rgb values (shared by ``replace``).
_GEOMETRY_KEYS = ("t", "x", "y", "s", "u", "pdf", "h", "wi", "wo", "mask", "factors", "valid")
#: Lattice steps per grid step used to measure the solid angle of each sample's cell.
SUBCELLS = 4
#: Samples whose wo grazes the horizon closer than this (cos theta_o) are unmeasured: there
#: rho = c / s is undefined (on the real files: ~30 grazing-incidence samples per file).
COS_MIN = 1e-6
#: Largest incident elevation of a sample direction (just above the horizon).
THETA_I_MAX = HALF_PI - 1e-12


# -- the tensor-file container ---------------------------------------------------------------


@dataclass(frozen=True)
class TensorField:
    """One entry of a tensor file's field table."""

    name: str
    code: int
    shape: tuple[int, ...]
    offset: int

    @property
    def dtype(self) -> np.dtype:
        return DTYPES[self.code]

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape, dtype=object)) * self.dtype.itemsize if self.shape else 0


def parse_fields(data: bytes, where: str = "tensor file",
                 size: int | None = None) -> dict[str, TensorField]:
    """Parse and check the header and field table of a tensor file's bytes.

    ``data`` holds the file, or at least its start up to the end of the field table when
    ``size`` (the whole file's size) is given. Every field must lie inside the file: a table
    claiming more bytes than the file holds is refused here, before any array is made.
    Raises :class:`FormatError` naming ``where``.
    """
    have = len(data)
    size = have if size is None else size
    if have < len(MAGIC) or not data.startswith(MAGIC):
        raise FormatError(f"{where}: not a tensor file (bad magic {bytes(data[:12])!r}, "
                          f"expected {MAGIC!r})")
    if have < HEADER.size:
        raise FormatError(f"{where}: truncated tensor file ({size} bytes, the header is "
                          f"{HEADER.size})")
    _, major, minor, count = HEADER.unpack_from(data)
    if (major, minor) != VERSION:
        raise FormatError(f"{where}: unsupported tensor file version {major}.{minor}; "
                          f"only {VERSION[0]}.{VERSION[1]} is supported")
    if count > MAX_FIELDS:
        raise FormatError(f"{where}: field table claims {count} fields (at most {MAX_FIELDS})")
    fields: dict[str, TensorField] = {}
    pos = HEADER.size
    for i in range(count):
        if pos + 2 > have:
            raise FormatError(f"{where}: truncated field table (field {i} of {count})")
        (length,) = struct.unpack_from("<H", data, pos)
        pos += 2
        if pos + length + FIELD_HEAD.size > have:
            raise FormatError(f"{where}: truncated field table (field {i} of {count})")
        try:
            name = bytes(data[pos:pos + length]).decode("utf-8")
        except UnicodeDecodeError:
            raise FormatError(f"{where}: field {i} has a name that is not UTF-8") from None
        pos += length
        ndim, code, offset = FIELD_HEAD.unpack_from(data, pos)
        pos += FIELD_HEAD.size
        if code not in DTYPES:
            raise FormatError(f"{where}: field {name!r} has unknown dtype code {code}; valid "
                              f"codes: {choices(str(c) for c in DTYPES)}")
        if ndim > MAX_NDIM:
            raise FormatError(f"{where}: field {name!r} has {ndim} dimensions (at most "
                              f"{MAX_NDIM})")
        if pos + 8 * ndim > have:
            raise FormatError(f"{where}: truncated field table (shape of field {name!r})")
        shape = struct.unpack_from(f"<{ndim}Q", data, pos)
        pos += 8 * ndim
        field = TensorField(name, code, tuple(int(n) for n in shape), int(offset))
        if field.offset + field.nbytes > size:
            raise FormatError(
                f"{where}: field {name!r} claims {field.nbytes} bytes at offset {field.offset} "
                f"but the file has only {size} bytes (truncated or corrupt)"
            )
        if any(n > size for n in field.shape):  # (a zero dimension hides it from nbytes)
            raise FormatError(f"{where}: field {name!r} has shape {list(field.shape)}, larger "
                              f"than the file's {size} bytes (corrupt)")
        if name in fields:
            raise FormatError(f"{where}: field {name!r} appears twice")
        fields[name] = field
    return fields


def field_array(data: bytes, field: TensorField) -> np.ndarray:
    """A read-only array view of a field's data (native byte order copy for non-native)."""
    count = int(np.prod(field.shape, dtype=np.int64)) if field.shape else 0
    a = np.frombuffer(data, dtype=field.dtype, count=count, offset=field.offset)
    return a.reshape(field.shape)


def tensor_file(fields: dict[str, np.ndarray]) -> bytes:
    """The bytes of a tensor file holding ``fields`` (name -> array or str), in order.

    Laid out as the RGL tools write it: header, field table, then each field's data aligned to
    8 bytes (zero padding). Arrays must have one of the dtypes of :data:`DTYPES`.
    """
    codes = {dt: code for code, dt in DTYPES.items()}
    arrays = {}
    for name, v in fields.items():
        a = np.frombuffer(v.encode(), np.uint8) if isinstance(v, str) else np.asarray(v)
        a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
        if a.dtype not in codes:
            raise ValueError(f"field {name!r}: unsupported dtype {a.dtype}")
        arrays[name] = a
    head = bytearray(HEADER.pack(MAGIC, *VERSION, len(arrays)))
    slots = {}
    for name, a in arrays.items():
        label = name.encode()
        head += struct.pack("<H", len(label)) + label + struct.pack("<HB", a.ndim, codes[a.dtype])
        slots[name] = len(head)
        head += struct.pack("<Q", 0) + struct.pack(f"<{a.ndim}Q", *a.shape)
    out = head
    for name, a in arrays.items():
        pos = (len(out) + 7) // 8 * 8
        out += bytes(pos - len(out))
        out[slots[name]:slots[name] + 8] = struct.pack("<Q", pos)
        out += a.tobytes()
    return bytes(out)


# -- the warps (Mitsuba's Marginal2D, vectorized) -----------------------------------------------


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


# -- the format --------------------------------------------------------------------------------

#: Required fields: name -> (dtype code, ndim).
REQUIRED = {
    "description": (1, 1),
    "theta_i": (10, 1),
    "phi_i": (10, 1),
    "ndf": (10, 2),
    "sigma": (10, 2),
    "vndf": (10, 4),
    "luminance": (10, 4),
    "rgb": (10, 5),
    "jacobian": (1, 1),
    "valid": (1, 1),
}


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
        arrays = _check_fields(data, fields, where)
        self._data = data
        self._fields = fields
        self.theta_i = arrays["theta_i"].astype(np.float64)
        self.phi_i = arrays["phi_i"].astype(np.float64)
        self.rgb = arrays["rgb"]
        self.luminance = arrays["luminance"]
        self.description = bytes(arrays["description"]).decode("utf-8", "replace")
        self.jacobian = bool(arrays["jacobian"][0])
        self._ndf = arrays["ndf"].astype(np.float64)
        self._sigma = arrays["sigma"].astype(np.float64)
        self._vndf_raw = arrays["vndf"]
        self._valid_bits = arrays["valid"]
        self.resolution = self.rgb.shape[-1]
        self._vndf: Warp2D | None = None
        self._cache: dict[str, np.ndarray] = {}

    # -- reading and writing -------------------------------------------------------------

    @classmethod
    def sniff(cls, head: bytes) -> bool:
        return head.startswith(MAGIC)

    @classmethod
    def read(cls, path: str | os.PathLike) -> RglBrdf:
        """Read a tensor file: its header and field table first, then only the bytes its
        fields claim (never more than the file holds, nor :data:`MAX_FILE_BYTES`)."""
        path = Path(path)
        f, size = open_regular(path)  # a FIFO, device or folder is refused before any read
        try:
            with f:
                head = f.read(min(size, MAX_TABLE_BYTES))
                fields = parse_fields(head, str(path), size=size)
                end = max((x.offset + x.nbytes for x in fields.values()), default=len(head))
                if end > MAX_FILE_BYTES:
                    raise FormatError(f"{path}: fields claim {end} bytes, too large for an RGL "
                                      f"tensor file (at most {MAX_FILE_BYTES})")
                data = head[:end] + f.read(max(0, end - len(head)))
        except OSError as exc:
            raise FormatError(f"{path}: cannot read ({exc.strerror})") from None
        if len(data) < end:  # the file shrank while it was read
            raise FormatError(f"{path}: truncated tensor file (read {len(data)} of {end} bytes)")
        return cls(data, path)

    def to_bytes(self) -> bytes:
        return self._data

    # -- geometry of the samples ---------------------------------------------------------

    @property
    def vndf(self) -> Warp2D:
        """The VNDF warp (sample square <-> half-vector square), parameterized by theta_i."""
        if self._vndf is None:
            self._vndf = Warp2D(self._vndf_raw[0], self.theta_i)
        return self._vndf

    @property
    def shape(self) -> tuple[int, int, int]:
        """(n_theta_i, R, R) of the sample grid."""
        return (len(self.theta_i), self.resolution, self.resolution)

    def _grid(self) -> dict[str, np.ndarray]:
        """Per-sample geometry: slice index, half-vector square point u, VNDF pdf, wi, wo, h."""
        if "u" in self._cache:
            return self._cache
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
        self._cache.update(t=t_idx, x=xx, y=yy, s=s, u=u, pdf=pdf, h=h, wi=wi, wo=wo)
        return self._cache

    def _ndf_at(self, u: np.ndarray) -> np.ndarray:
        return bilinear(self._ndf, u[:, 0], u[:, 1])

    def _sigma_at(self, theta_i: np.ndarray, phi_i: np.ndarray) -> np.ndarray:
        return bilinear(self._sigma, theta2u(theta_i), phi2u(phi_i))

    @property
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
        if "mask" not in self._cache:
            n = int(np.prod(self.shape))
            bits = np.unpackbits(self._valid_bits)[:n].astype(bool)
            above = self._grid()["wo"][:, 2] > 0
            if np.mean(bits == above) < 0.5:
                bits = ~bits
            self._cache["mask"] = bits.reshape(self.shape)
        return self._cache["mask"]

    # -- the coefficient view ------------------------------------------------------------

    @property
    def coefficients(self) -> np.ndarray:
        if "c" not in self._cache:
            c = np.moveaxis(self.rgb[0].astype(np.float64), 1, -1).reshape(-1, 3)
            c.flags.writeable = False
            self._cache["c"] = c
        return self._cache["c"]

    @property
    def factors(self) -> np.ndarray:
        if "factors" not in self._cache:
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
            self._cache["factors"] = s
        return self._cache["factors"]

    @property
    def valid(self) -> np.ndarray:
        if "valid" not in self._cache:
            ok = self.mask.ravel() & (self.factors[:, 0] > 0)
            v = np.repeat(ok[:, None], 3, axis=1)
            v.flags.writeable = False
            self._cache["valid"] = v
        return self._cache["valid"]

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
        buf = bytearray(self._data)
        _write_field(buf, self._fields["rgb"], rgb)
        _write_field(buf, self._fields["luminance"], lum.reshape(self.luminance.shape))
        out = RglBrdf(bytes(buf), path=None)
        # same sampling: share the geometry (warp, directions, factors, mask, weights)
        out._vndf = self._vndf
        for key in _GEOMETRY_KEYS:
            if key in self._cache:
                out._cache[key] = self._cache[key]
        for name in ("directions", "weights"):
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
        if idx.size >= NUMBA_MIN_PAIRS and _kernel() is not None:
            self._kernel_eval(wi, wo, interpolation == "nearest", out, measured)
        elif idx.size:
            value, measured[idx] = self._brdf_cos(wi[idx], wo[idx], interpolation)
            out[idx] = value / wo[idx, 2:3]
        out[np.isnan(wi).any(axis=1) | np.isnan(wo).any(axis=1)] = np.nan
        return out.reshape((*shape[:-1], 3)), measured.reshape(shape[:-1])

    def _kernel_eval(self, wi, wo, nearest: bool, out, measured) -> None:
        """The numba path of :meth:`evaluate_measured` (same formulas, one pass per pair)."""
        from .._parallel import LOCK

        v = self.vndf
        with LOCK:  # a parallel kernel: one launch at a time
            _kernel()(
                wi, wo, self.theta_i, v.data, v.cond, v.marg, v.shape[0], v.shape[1],
                self._rgb64(), self.resolution, self._ndf, self._sigma, self.mask.ravel(),
                self.jacobian, nearest, out, measured,
            )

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
        grid = self._rgb64()  # (T * R * R, 3)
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

    def _rgb64(self) -> np.ndarray:
        if "rgb64" not in self._cache:
            g = np.moveaxis(self.rgb[0].astype(np.float64), 1, -1).reshape(-1, 3)
            self._cache["rgb64"] = np.ascontiguousarray(g)
        return self._cache["rgb64"]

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


def _write_field(buf: bytearray, field: TensorField, values: np.ndarray) -> None:
    raw = np.ascontiguousarray(values, dtype=field.dtype).tobytes()
    if len(raw) != field.nbytes:  # pragma: no cover - shapes are checked by the caller
        raise ValueError(f"field {field.name!r}: {len(raw)} bytes, expected {field.nbytes}")
    buf[field.offset:field.offset + field.nbytes] = raw


def _check_fields(data: bytes, fields: dict[str, TensorField], where: str) -> dict:
    """Check names, dtypes and shapes of an isotropic RGB file; return the arrays."""
    missing = [n for n in REQUIRED if n not in fields]
    if missing:
        hint = ""
        if "rgb" in missing and "spectra" in fields:
            hint = " (a spectral file: only the RGB version, *_rgb.bsdf, is supported)"
        raise FormatError(f"{where}: missing field{'s' if len(missing) > 1 else ''} "
                          f"{choices(missing).replace(' or ', ' and ')}{hint}; "
                          f"an RGL RGB file has {choices(REQUIRED).replace(' or ', ' and ')}")
    for name, (code, ndim) in REQUIRED.items():
        f = fields[name]
        if f.code != code:
            raise FormatError(f"{where}: field {name!r} has dtype {DTYPE_NAMES[f.code]}, "
                              f"expected {DTYPE_NAMES[code]}")
        if len(f.shape) != ndim:
            raise FormatError(f"{where}: field {name!r} has {len(f.shape)} dimensions "
                              f"{list(f.shape)}, expected {ndim}")
    arrays = {n: field_array(data, fields[n]) for n in REQUIRED}
    n_t = fields["theta_i"].shape[0]
    n_p = fields["phi_i"].shape[0]
    if n_p != 1:
        raise FormatError(f"{where}: phi_i has {n_p} entries; only isotropic measurements "
                          f"(phi_i with 1 entry) are supported")
    if n_t < 2:
        raise FormatError(f"{where}: theta_i has {n_t} entries, at least 2 are needed")
    rgb = fields["rgb"].shape
    res = rgb[-1]
    expect = {
        "rgb": (1, n_t, 3, res, res),
        "luminance": (1, n_t, res, res),
        "jacobian": (1,),
        "valid": ((n_t * res * res + 7) // 8,),
    }
    vndf = fields["vndf"].shape
    if vndf[:2] != (1, n_t) or vndf[2] < 2 or vndf[3] < 2:
        raise FormatError(f"{where}: field 'vndf' has shape {list(vndf)}, expected "
                          f"[1, {n_t}, H, W] with H, W >= 2")
    for name in ("ndf", "sigma"):
        shp = fields[name].shape
        if shp[0] < 2 or shp[1] < 2:
            raise FormatError(f"{where}: field {name!r} has shape {list(shp)}, expected "
                              f"[H, W] with H, W >= 2")
    if res < 2:
        raise FormatError(f"{where}: field 'rgb' has shape {list(rgb)}, expected "
                          f"[1, {n_t}, 3, R, R] with R >= 2")
    for name, shp in expect.items():
        if fields[name].shape != shp:
            raise FormatError(f"{where}: field {name!r} has shape {list(fields[name].shape)}, "
                              f"expected {list(shp)}")
    for name in ("theta_i", "phi_i", "ndf", "sigma", "vndf", "luminance", "rgb"):
        a = arrays[name]
        bad = ~np.isfinite(a)
        if bad.any():
            raise FormatError(f"{where}: field {name!r} holds {int(bad.sum())} non-finite "
                              f"values (NaN/inf)")
    th = arrays["theta_i"].astype(np.float64)
    if np.any(np.diff(th) <= 0) or th[0] < 0 or th[-1] > HALF_PI + 1e-6:
        raise FormatError(f"{where}: theta_i must increase within [0, pi/2], got "
                          f"{np.round(th, 4).tolist()}")
    if (arrays["vndf"] < 0).any() or (arrays["ndf"] < 0).any() or (arrays["sigma"] <= 0).any():
        raise FormatError(f"{where}: vndf and ndf must be >= 0 and sigma > 0")
    empty = np.flatnonzero(arrays["vndf"].reshape(n_t, -1).sum(axis=1, dtype=np.float64) <= 0)
    if empty.size:
        raise FormatError(f"{where}: field 'vndf' is all zero for theta_i slice(s) "
                          f"{empty.tolist()}; the warp needs a positive density")
    return arrays


# -- the numba kernel of the evaluation (compiled on first use) ---------------------------------

#: Pair count from which :meth:`RglBrdf.evaluate_measured` uses the numba kernel.
NUMBA_MIN_PAIRS = 20000
_KERNEL: list = []
_prange = range


def _kernel():
    """The compiled evaluation kernel, or None when numba is unavailable (numpy path)."""
    if not _KERNEL:
        try:
            import numba
        except ImportError:  # pragma: no cover - numba is a dependency
            _KERNEL.append(None)
        else:
            g = globals()
            g["_prange"] = numba.prange
            g["_lerp_lookup"] = numba.njit(cache=True)(_lerp_lookup)
            g["_bilinear_at"] = numba.njit(cache=True)(_bilinear_at)
            _KERNEL.append(numba.njit(parallel=True, cache=True)(_evaluate_pairs))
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


def _evaluate_pairs(wi, wo, thetas, data, cond, marg, h, wd, rgb, r, ndf, sigma, mask,
                    jacobian, nearest, out, measured):  # pragma: no cover - compiled by numba
    """rho and the measured flag per pair, as RglBrdf._brdf_cos / evaluate_measured."""
    n_t = thetas.shape[0]
    rr = r * r
    ndf_h, ndf_w = ndf.shape
    sig_h, sig_w = sigma.shape
    ndf_flat = ndf.ravel()
    sig_flat = sigma.ravel()
    for j in _prange(wi.shape[0]):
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
