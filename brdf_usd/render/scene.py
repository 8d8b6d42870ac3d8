"""The preview scene, defined once and shared by the GLSL renderer and the numpy reference.

World space: y up, the camera on +z looking at a unit sphere at the origin. Pixel (row r from the
top, column c) looks through NDC ((2 (c + 0.5) / W - 1), (1 - 2 (r + 0.5) / H)). Lights are
directional: a unit direction towards the light and an RGB irradiance at normal incidence, so
a pixel shows sum_l rho(wi_l, wo) E_l max(cos_i, 0) (1/sr x W/m^2 = W/(m^2 sr), radiance).
An environment map becomes such a set of lights by deterministic stratified importance sampling
(:func:`environment_lights`), or lights the sphere itself (``Scene.environment``, sampled with MIS).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import FormatError, ParameterValueError
from .latlong import latlong_directions

if TYPE_CHECKING:  # pragma: no cover
    from .environment import Environment


@dataclass(frozen=True)
class Camera:
    """A pinhole camera at ``(0, 0, distance)`` looking at the origin, y up.

    ``fov_deg`` is the vertical field of view; the default frames the unit sphere at ~85% of the
    image height.
    """

    distance: float = 4.0
    fov_deg: float = 34.0

    def __post_init__(self):
        if not self.distance > 1.0:
            raise ParameterValueError(
                f"camera distance {self.distance} must be > 1 (outside the unit sphere)"
            )
        if not 0.0 < self.fov_deg < 180.0:
            raise ParameterValueError(f"camera fov_deg {self.fov_deg} must be in (0, 180)")

    @property
    def eye(self) -> np.ndarray:
        return np.array([0.0, 0.0, self.distance])

    def basis(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right * tan(fov/2) * aspect, up * tan(fov/2), forward): ray = forward + x r + y u."""
        t = math.tan(math.radians(self.fov_deg) / 2.0)
        return (np.array([t * width / height, 0.0, 0.0]), np.array([0.0, t, 0.0]),
                np.array([0.0, 0.0, -1.0]))


@dataclass(frozen=True)
class Lights:
    """Directional lights: ``directions`` (K, 3) unit, towards the light; ``radiance`` (K, 3)
    the irradiance each delivers at normal incidence (linear Rec.709 RGB)."""

    directions: np.ndarray
    radiance: np.ndarray
    names: tuple[str, ...] = field(default=())

    def __post_init__(self):
        d = np.asarray(self.directions, np.float64).reshape(-1, 3)
        e = np.asarray(self.radiance, np.float64).reshape(-1, 3)
        if d.shape != e.shape:
            raise ParameterValueError(
                f"lights: {d.shape[0]} directions but {e.shape[0]} radiance values"
            )
        n = np.linalg.norm(d, axis=1, keepdims=True)
        if np.any(n == 0) or not np.all(np.isfinite(d)) or not np.all(np.isfinite(e)):
            raise ParameterValueError("lights: directions must be non-zero and finite")
        object.__setattr__(self, "directions", d / n)
        object.__setattr__(self, "radiance", e)

    def __len__(self) -> int:
        return self.directions.shape[0]

    def batches(self, size: int):
        """Consecutive groups of at most ``size`` lights (one render pass each)."""
        for i in range(0, len(self), size):
            yield Lights(self.directions[i : i + size], self.radiance[i : i + size])


def _dir(x: float, y: float, z: float) -> list[float]:
    return [x, y, z]


#: The default lookdev rig: a warm key from the upper left, a cool fill from the right and a rim
#: light from behind, above.
LOOKDEV_RIG = Lights(
    directions=np.array([_dir(-1.0, 1.0, 1.2), _dir(1.0, 0.1, 0.8), _dir(0.4, 0.9, -1.0)]),
    radiance=np.array([[2.6, 2.5, 2.3], [0.55, 0.6, 0.7], [1.4, 1.4, 1.5]]),
    names=("key", "fill", "rim"),
)

#: Linear grey of the background where the ray misses the sphere.
BACKGROUND = (0.18, 0.18, 0.18)


@dataclass(frozen=True)
class Scene:
    """Camera, lights and background of a preview.

    With an ``environment`` (:class:`~brdf_usd.render.environment.Environment`) the sphere is
    lit by it instead of ``lights``, integrated by multiple importance sampling (the renderer's
    ``sphere_env.frag``); ``Scene()`` alone is the three-light rig, which the numpy reference
    renders too.
    """

    camera: Camera = field(default_factory=Camera)
    lights: Lights = LOOKDEV_RIG
    background: tuple[float, float, float] = BACKGROUND
    environment: Environment | None = None


def onb(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent and bitangent around unit normals (..., 3) (Duff et al. 2017), as common.glsl."""
    s = np.where(n[..., 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (s + n[..., 2])
    c = n[..., 0] * n[..., 1] * a
    t = np.stack([1.0 + s * n[..., 0] ** 2 * a, s * c, -s * n[..., 0]], axis=-1)
    b = np.stack([c, s + n[..., 1] ** 2 * a, -n[..., 1]], axis=-1)
    return t, b


@dataclass(frozen=True)
class Geometry:
    """Per-pixel sphere hits of a camera: ``hit`` (H, W) bool and, at the hits (M = hit.sum()),
    the world normal ``n``, tangent ``t``, bitangent ``b`` and local view direction ``wo``
    (M, 3), in row-major pixel order."""

    hit: np.ndarray
    n: np.ndarray
    t: np.ndarray
    b: np.ndarray
    wo: np.ndarray

    def local(self, directions: np.ndarray) -> np.ndarray:
        """World directions (K, 3) in every hit's local frame: (M, K, 3)."""
        d = np.asarray(directions, np.float64)
        return np.stack([self.t @ d.T, self.b @ d.T, self.n @ d.T], axis=-1)


def geometry(camera: Camera, width: int, height: int) -> Geometry:
    """The sphere hits of every pixel centre, in float64 (the reference of sphere.frag)."""
    right, up, forward = camera.basis(width, height)
    x = 2.0 * (np.arange(width) + 0.5) / width - 1.0
    y = 1.0 - 2.0 * (np.arange(height) + 0.5) / height
    d = forward + x[None, :, None] * right + y[:, None, None] * up
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    eye = camera.eye
    b = d @ eye
    disc = b * b - (eye @ eye - 1.0)
    hit = disc >= 0.0
    dh = d[hit]
    p = eye + (-b[hit] - np.sqrt(disc[hit]))[:, None] * dh
    n = p / np.linalg.norm(p, axis=-1, keepdims=True)
    t, bt = onb(n)
    v = -dh
    wo = np.stack([np.sum(v * t, -1), np.sum(v * bt, -1), np.sum(v * n, -1)], axis=-1)
    return Geometry(hit, n, t, bt, wo)


# -- environment maps ----------------------------------------------------------------------

ENV_EXTENSIONS = (".exr", ".hdr")


def environment_lights(image: np.ndarray, count: int = 256, seed: int = 0) -> Lights:
    """Directional lights that sample a lat-long environment ``image`` (H, W, >=3), linear.

    Deterministic stratified importance sampling: ``count`` points of a jittered
    sqrt(count) x sqrt(count) grid (fixed seed) mapped through the inverse CDFs of
    (luminance + 5% of its mean) x sin(theta); each light carries L / (pdf count), so the
    lights' sum estimates the integral of rho L cos over the sphere of directions.
    """
    from .environment import clean, distribution

    rgb = clean(image)
    if count < 1:
        raise ParameterValueError(f"environment samples {count} must be at least 1")
    h, w = rgb.shape[:2]
    dist = distribution(rgb)
    p, row_cdf, col_cdf = dist.p, dist.row_cdf, dist.col_cdf
    rows = p.sum(axis=1)
    side = math.isqrt(count - 1) + 1
    rng = np.random.default_rng(seed)
    cells = np.arange(count)
    u1 = (cells % side + rng.random(count)) / side
    u2 = ((cells // side) + rng.random(count)) / math.ceil(count / side)
    r = np.clip(np.searchsorted(row_cdf, u1 * row_cdf[-1], side="right") - 1, 0, h - 1)
    fr = (u1 * row_cdf[-1] - row_cdf[r]) / np.maximum(rows[r], 1e-300)
    cdf_r = col_cdf[r]
    c = np.clip(_row_search(cdf_r, u2) - 1, 0, w - 1)
    k = np.arange(count)
    fc = (u2 - cdf_r[k, c]) / np.maximum(cdf_r[k, c + 1] - cdf_r[k, c], 1e-300)
    v = (r + np.clip(fr, 0.0, 1.0)) / h
    u = (c + np.clip(fc, 0.0, 1.0)) / w
    dirs = latlong_directions(u, v)
    # pdf in solid angle: p_pixel / (pixel area in (u, v) = 1/(W H)) / (2 pi^2 sin(theta)).
    sin_at = np.maximum(np.sin(np.pi * v), 1e-8)
    pdf = p[r, c] * (w * h) / (2.0 * np.pi**2 * sin_at)
    radiance = rgb[r, c] / (pdf * count)[:, None]
    return Lights(dirs, radiance)


def _row_search(cdf: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Per-row searchsorted: index of the first entry of each row of ``cdf`` above ``u``."""
    return np.sum(cdf <= u[:, None], axis=1)


def read_environment(path: str | os.PathLike) -> np.ndarray:
    """A lat-long environment map (EXR or HDR) as linear float32 (H, W, 3), read by OIIO.

    Raises
    ------
    FormatError
        With one line saying why when the path is missing, a folder, not an EXR/HDR image or
        truncated (OIIO's own messages repeat and span lines; only their first line is kept).
    """
    path = Path(path)
    if path.suffix.lower() not in ENV_EXTENSIONS:
        from ..errors import choices

        raise FormatError(
            f"{path}: not an environment map; valid extensions: {choices(ENV_EXTENSIONS)}"
        )
    if path.is_dir():
        raise FormatError(f"{path}: is a folder, not an environment map")
    if not path.is_file():
        raise FormatError(f"{path}: no such environment map")
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise FormatError(f"{path}: cannot read environment map ({_first_line(oiio.geterror())})")
    try:
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT) if (
            spec.width > 0 and spec.height > 0 and spec.nchannels > 0) else None
        why = _first_line(inp.geterror()) or "no pixels"
    finally:
        inp.close()
    if pixels is None or np.asarray(pixels).size == 0:
        raise FormatError(f"{path}: cannot read environment map ({why})")
    pixels = np.asarray(pixels, np.float32).reshape(spec.height, spec.width, spec.nchannels)
    if pixels.shape[2] < 3:
        pixels = np.repeat(pixels[..., :1], 3, axis=2)
    return np.ascontiguousarray(pixels[..., :3])


def _first_line(message: str) -> str:
    """The first non-empty line of an OIIO error (its messages repeat, one per retry)."""
    lines = [ln.strip() for ln in str(message or "").splitlines() if ln.strip()]
    return lines[0] if lines else ""
