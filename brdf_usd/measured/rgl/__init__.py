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

``RglBrdf.replace`` keeps the source bytes and rewrites only the ``rgb`` and ``luminance``
payloads, so an unedited file is written back byte for byte. :mod:`.writer` builds a new
parameterisation (NDF, sigma, VNDF and luminance warps, rgb samples) for any isotropic measured
BRDF, and re-places the samples of an edit whose lobe changed.
"""


from .brdf import COS_MIN, LUMINANCE_WEIGHTS, SUBCELLS, THETA_I_MAX, RglBrdf
from .tensor import (
    DTYPE_NAMES,
    DTYPES,
    FIELD_HEAD,
    HEADER,
    MAGIC,
    MAX_FIELDS,
    MAX_FILE_BYTES,
    MAX_NDIM,
    MAX_TABLE_BYTES,
    REQUIRED,
    VERSION,
    TensorField,
    check_fields,
    field_array,
    parse_fields,
    tensor_file,
    write_field,
)
from .warp import (
    HALF_PI,
    Warp2D,
    bilinear,
    elevation,
    find_interval,
    param_weights,
    phi2u,
    theta2u,
    u2phi,
    u2theta,
)

__all__ = [
    "COS_MIN", "DTYPES", "DTYPE_NAMES", "FIELD_HEAD", "HALF_PI", "HEADER", "LUMINANCE_WEIGHTS",
    "MAGIC", "MAX_FIELDS", "MAX_FILE_BYTES", "MAX_NDIM", "MAX_TABLE_BYTES", "REQUIRED",
    "SUBCELLS", "THETA_I_MAX", "VERSION", "RglBrdf", "TensorField", "Warp2D", "bilinear",
    "check_fields", "elevation", "field_array", "find_interval", "param_weights",
    "parse_fields", "phi2u", "tensor_file", "theta2u", "u2phi", "u2theta", "write_field",
]
