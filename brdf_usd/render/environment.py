"""Lat-long environment maps for previews: their importance distribution and the studio map.

The sampling density over the map is proportional to (luminance + 5% of its mean) x sin(theta)
per pixel (piecewise constant), drawn by inverting a marginal CDF over rows and a conditional
CDF over the columns of the chosen row (Pharr et al., *PBRT* 3rd ed., 13.6.7 and 14.2.4). The
shaders invert the CDFs exactly (monotone, so a stratified point set stays stratified) through a
guide table (Chen & Asau 1974): for u in [j/n, (j+1)/n) the bin lies between guide[j] and
guide[j+1], the last bins whose CDF is <= j/n and (j+1)/n, and a binary search there is short.
In solid angle, a pixel's density is p_pixel W H / (2 pi^2 sin(theta)).
:func:`studio_environment` is a procedural studio (softboxes and a floor/sky gradient) that
needs no download.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..colour import REC709_LUMINANCE
from ..errors import ParameterValueError
from .latlong import latlong_directions

#: Samples per pixel of an environment preview (each: one BRDF and one environment sample).
DEFAULT_SAMPLES = 256
#: Widest map kept on the GPU; wider maps are box-filtered down by an integer factor.
MAX_WIDTH = 2048
#: Share of the mean luminance added to every pixel's sampling weight (dark areas stay
#: reachable, so the estimator stays unbiased where the map is black).
FLOOR = 0.05
_LUMA = REC709_LUMINANCE


@dataclass(frozen=True)
class Distribution:
    """The importance distribution of a lat-long map (H, W).

    ``p`` (H, W) the probability of each pixel, ``row_cdf`` (H + 1) the marginal CDF over rows,
    ``col_cdf`` (H, W + 1) the conditional CDF over each row's columns (both from 0 to 1).
    """

    p: np.ndarray
    row_cdf: np.ndarray
    col_cdf: np.ndarray

    @cached_property
    def row_table(self) -> np.ndarray:
        """(1, H + 1, 2) float32: the marginal CDF and its guide table (:func:`guided_cdf`)."""
        return guided_cdf(self.row_cdf[None])

    @cached_property
    def col_table(self) -> np.ndarray:
        """(H, W + 1, 2) float32: each row's conditional CDF and its guide table."""
        return guided_cdf(self.col_cdf)

    @property
    def density(self) -> np.ndarray:
        """p W H: the density over (u, v) in [0, 1]^2 (mean 1), per pixel."""
        h, w = self.p.shape
        return self.p * (w * h)


def guided_cdf(cdf: np.ndarray) -> np.ndarray:
    """CDFs (R, n + 1), 0 to 1 per row, with their guide tables: (R, n + 1, 2) float32 of
    (cdf[k], guide[k]), guide[j] the last bin k < n whose CDF value is <= j / n."""
    m = cdf.shape[1]
    n = m - 1
    c = cdf.astype(np.float32).astype(np.float64)  # the values the shader compares with
    levels = np.arange(m) / n
    guide = np.stack([np.searchsorted(r, levels, side="right") - 1 for r in c])
    guide = np.clip(guide, 0, n - 1)
    return np.stack([c, guide], axis=-1).astype(np.float32)


def distribution(rgb: np.ndarray) -> Distribution:
    """The :class:`Distribution` of a linear lat-long image (H, W, 3), non-negative."""
    h = rgb.shape[0]
    lum = rgb @ _LUMA
    sin_t = np.sin(np.pi * (np.arange(h) + 0.5) / h)
    weight = (lum + FLOOR * max(float(lum.mean()), 1e-12)) * sin_t[:, None]
    p = weight / weight.sum()
    rows = p.sum(axis=1)
    row_cdf = np.concatenate([[0.0], np.cumsum(rows)])
    row_cdf /= row_cdf[-1]
    col_cdf = np.concatenate([np.zeros((h, 1)), np.cumsum(p, axis=1)], axis=1)
    col_cdf = col_cdf / np.maximum(col_cdf[:, -1:], 1e-300)
    col_cdf[:, -1] = 1.0
    return Distribution(p, row_cdf, col_cdf)


def clean(image: np.ndarray, dtype=np.float64) -> np.ndarray:
    """An environment image as finite, non-negative RGB (H, W, 3) of ``dtype`` (one copy, then
    cleaned in place: an 8k float32 map is not multiplied in memory); checked."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] < 3 or img.shape[0] < 1 or img.shape[1] < 1:
        raise ParameterValueError(f"environment image must be (H, W, 3), got {img.shape}")
    rgb = np.array(img[..., :3], dtype=dtype)
    np.nan_to_num(rgb, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(rgb, 0.0, None, out=rgb)


def shrink(rgb: np.ndarray, max_width: int = MAX_WIDTH) -> np.ndarray:
    """Box-filter a lat-long image down by the smallest integer factor that fits ``max_width``
    (rows and columns alike, rows by at most the height; a ragged edge is dropped)."""
    h, w = rgb.shape[:2]
    f = -(-w // max_width)
    if f <= 1:
        return rgb
    fh = min(f, h)
    hh, ww = h // fh, w // f
    return rgb[: hh * fh, : ww * f].reshape(hh, fh, ww, f, 3).mean(axis=(1, 3))


@dataclass(frozen=True, eq=False)
class Environment:
    """A lat-long environment lighting the preview sphere, sampled with MIS by the renderer.

    ``image`` (H, W, 3) linear RGB radiance (u = 0.5 is -z, behind the sphere; v = 0 is +y, as
    :func:`brdf_usd.render.latlong.latlong_directions`), ``name`` says where it came from and
    ``samples`` is the sample count per pixel.
    """

    image: np.ndarray = field(repr=False)
    name: str = "environment"
    samples: int = DEFAULT_SAMPLES

    def __post_init__(self):
        rgb = shrink(clean(self.image, np.float32)).astype(np.float32)
        object.__setattr__(self, "image", rgb)
        if not 1 <= int(self.samples) <= 1 << 20:
            raise ParameterValueError(f"environment samples {self.samples} must be in 1..1048576")
        object.__setattr__(self, "samples", int(self.samples))

    @cached_property
    def key(self) -> str:
        """A hash of the pixels (16 hex digits): the same map gives the same previews."""
        return hashlib.sha256(np.ascontiguousarray(self.image).tobytes()).hexdigest()[:16]

    @cached_property
    def distribution(self) -> Distribution:
        return distribution(self.image.astype(np.float64))

    def with_samples(self, samples: int) -> Environment:
        """The same map with another sample count (shares the pixels and their distribution)."""
        env = Environment.__new__(Environment)
        env.__dict__.update({k: v for k, v in self.__dict__.items()
                             if k in ("key", "distribution")})
        object.__setattr__(env, "image", self.image)
        object.__setattr__(env, "name", self.name)
        object.__setattr__(env, "samples", int(samples))
        if not 1 <= env.samples <= 1 << 20:
            raise ParameterValueError(f"environment samples {samples} must be in 1..1048576")
        return env

    def __repr__(self) -> str:
        h, w = self.image.shape[:2]
        return f"Environment({self.name!r}, {w}x{h}, {self.key}, samples={self.samples})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Environment) and repr(self) == repr(other)

    def __hash__(self) -> int:
        return hash(repr(self))


# -- the built-in studio -------------------------------------------------------------------


def _box(d: np.ndarray, centre, size_deg: tuple[float, float], softness: float) -> np.ndarray:
    """A soft rectangular light (0..1) around unit direction ``centre``: angular half-sizes
    ``size_deg`` (horizontal, vertical), edges blurred over ``softness`` of the size."""
    c = np.asarray(centre, np.float64)
    c = c / np.linalg.norm(c)
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(up, c)
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-9 else np.array(
        [1.0, 0.0, 0.0])
    top = np.cross(c, right)
    front = d @ c
    x = np.arctan2(d @ right, front)
    y = np.arctan2(d @ top, front)
    sx, sy = (math.radians(s) for s in size_deg)

    def edge(t, s):
        return np.clip((s - np.abs(t)) / (softness * s) + 0.5, 0.0, 1.0)

    return np.where(front > 0.0, edge(x, sx) * edge(y, sy), 0.0)


def studio_environment(width: int = 512) -> np.ndarray:
    """A procedural photo studio as a linear lat-long image (width/2, width, 3), float32.

    A warm key softbox upper left of the camera, a cool, dimmer fill on the right, a narrow rim
    strip behind and above, a dark grey floor rising to a lighter sky gradient. Pure numpy and
    deterministic (no download): the default light of previews.
    """
    if width < 8:
        raise ParameterValueError(f"studio environment width {width} must be at least 8")
    h = width // 2
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(h) + 0.5) / h
    d = latlong_directions(*np.meshgrid(u, v))
    y = d[..., 1]
    sky = np.array([0.32, 0.34, 0.38])
    horizon = np.array([0.20, 0.20, 0.21])
    floor = np.array([0.045, 0.042, 0.04])
    t = np.clip(y, 0.0, 1.0)[..., None]
    img = np.where(y[..., None] >= 0.0, horizon + (sky - horizon) * np.sqrt(t),
                   floor + (horizon - floor) * np.exp(12.0 * np.minimum(y, 0.0))[..., None])
    lights = (
        (( -1.0, 0.9, 1.1), (22.0, 15.0), 0.3, (9.0, 8.4, 7.6)),   # key
        ((1.2, 0.15, 0.8), (16.0, 22.0), 0.4, (1.4, 1.55, 1.8)),   # fill
        ((0.15, 0.75, -1.0), (36.0, 3.5), 0.3, (6.0, 6.0, 6.3)),   # rim strip
    )
    for centre, size, soft, colour in lights:
        img = img + _box(d, centre, size, soft)[..., None] * np.asarray(colour)
    return img.astype(np.float32)


def studio(samples: int = DEFAULT_SAMPLES) -> Environment:
    """The built-in studio (:func:`studio_environment`) as an :class:`Environment` (cached)."""
    return _studio().with_samples(samples)


_STUDIO: list[Environment] = []


def _studio() -> Environment:
    if not _STUDIO:
        _STUDIO.append(Environment(studio_environment(), "studio"))
    return _STUDIO[0]
