"""The ``tensor_file`` v1.0 container of RGL ``.bsdf`` files: its header and field table,
field arrays, the writer, and the checks of the isotropic RGB layout (:data:`REQUIRED`)."""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ...errors import FormatError, choices
from ..base import check_range
from .warp import HALF_PI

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
#: Largest file read (the real files are under 1 MB); with the sample bounds below, this keeps
#: every command under the memory budget of docs/security.md (1.5 GB peak RSS).
MAX_FILE_BYTES = 64 << 20
#: Largest measured grid: incident angles x resolution^2 samples (the real files: 8 x 32^2;
#: this tool writes 24 x 96^2;
#: fitting and editing hold some 5 KB per sample, so this bounds them near 1 GB).
MAX_SAMPLES = 1 << 18
#: Largest VNDF table (incident angles x H x W; the real files: 8 x 128^2) and NDF / sigma
#: table (H x W; the real files: 2 x 128).
MAX_WARP_CELLS = 1 << 20
MAX_GRID_CELLS = 1 << 16
#: Bytes read first for the header and field table (the real tables are ~400 bytes); the rest
#: is read only as far as the fields that table declares.
MAX_TABLE_BYTES = 1 << 16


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


#: Field -> (elements per unit, the bound on units, what a unit is) of :func:`check_budget`.
_BUDGET = {"rgb": (3, "MAX_SAMPLES", "samples"), "luminance": (1, "MAX_SAMPLES", "samples"),
           "vndf": (1, "MAX_WARP_CELLS", "cells"), "ndf": (1, "MAX_GRID_CELLS", "cells"),
           "sigma": (1, "MAX_GRID_CELLS", "cells")}


def check_budget(fields: dict[str, TensorField], where: str) -> None:
    """Refuse, from the declared shapes alone (before any array is read or made), a file whose
    grids exceed :data:`MAX_SAMPLES`, :data:`MAX_WARP_CELLS` or :data:`MAX_GRID_CELLS`, or
    whose fields claim more than :data:`MAX_FILE_BYTES`: the memory budget of every command
    (docs/security.md). The error names the field, its size and the limit."""
    end = max((f.offset + f.nbytes for f in fields.values()), default=0)
    if end > MAX_FILE_BYTES:
        raise FormatError(f"{where}: fields claim {end} bytes, more than an RGL tensor file may "
                          f"hold ({MAX_FILE_BYTES} bytes, the memory budget)")
    limits = {"MAX_SAMPLES": MAX_SAMPLES, "MAX_WARP_CELLS": MAX_WARP_CELLS,
              "MAX_GRID_CELLS": MAX_GRID_CELLS}
    for name, (per, limit, unit) in _BUDGET.items():
        f = fields.get(name)
        if f is None:
            continue
        units = int(np.prod(f.shape, dtype=object)) // per if f.shape else 0
        if units > limits[limit]:
            raise FormatError(f"{where}: field {name!r} of shape {list(f.shape)} holds {units} "
                              f"{unit}, more than the {limits[limit]} this tool reads (the "
                              "memory budget)")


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


def write_field(buf: bytearray, field: TensorField, values: np.ndarray) -> None:
    raw = np.ascontiguousarray(values, dtype=field.dtype).tobytes()
    if len(raw) != field.nbytes:  # pragma: no cover - shapes are checked by the caller
        raise ValueError(f"field {field.name!r}: {len(raw)} bytes, expected {field.nbytes}")
    buf[field.offset:field.offset + field.nbytes] = raw



# -- the isotropic RGB layout ------------------------------------------------------------------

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


def check_fields(data: bytes, fields: dict[str, TensorField], where: str) -> dict:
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
    check_budget(fields, where)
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
        check_range(arrays[name], where, f"field {name!r}")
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
