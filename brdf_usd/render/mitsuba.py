"""Path-traced references with Mitsuba 3: the lookdev sphere of the GLSL preview (same camera,
same directional lights) rendered with Mitsuba's ``measured`` BSDF from an RGL tensor file.

A MERL (or any isotropic) source is written as a temporary RGL file first
(:func:`brdf_usd.measured.rgl.writer.resample`). Mitsuba's ``bsdf.eval`` returns
BRDF * cos(theta_o) in the local frame (z up); :func:`eval_rho` divides it out. The render is
linear radiance: directional lights are delta lights, so each pixel is
sum_l rho(wi_l, wo) E_l cos(theta_i), as the GLSL preview computes it at the pixel centre
(Mitsuba averages the pixel's area instead). Each light is rendered on its own and the
images summed: Mitsuba's emitter sampling picks one light per sample, which would add noise
where the exact sum over three delta lights has none.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .._extras import install_hint, require
from ..errors import RenderError
from .scene import Scene

#: What to install for these references.
EXTRA = install_hint("mitsuba")
#: The Mitsuba variant of the evaluations and the renders (CPU, RGB).
VARIANT = "scalar_rgb"


def import_mitsuba(variant: str = VARIANT):
    """The ``mitsuba`` module with ``variant`` set; :class:`RenderError` naming the extra when
    it is not installed."""
    mi = require("mitsuba", what="the Mitsuba 3 reference")
    # measured files may store slightly negative noise, which Mitsuba reports per sample
    mi.set_log_level(mi.LogLevel.Error)
    try:
        mi.set_variant(variant)
    except (AttributeError, ImportError, ValueError) as exc:
        raise RenderError(f"Mitsuba variant {variant!r} is unavailable: {exc}") from None
    return mi


def load_measured(path: str | os.PathLike):
    """Mitsuba's ``measured`` BSDF of an RGL tensor file."""
    mi = import_mitsuba()
    return mi.load_dict({"type": "measured", "filename": str(path)})


def eval_rho(bsdf, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """rho (M, 3) in 1/sr from Mitsuba's ``bsdf.eval`` (BRDF * cos(theta_o)) at local pairs."""
    mi = import_mitsuba()
    ctx = mi.BSDFContext()
    si = mi.SurfaceInteraction3f()
    si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
    out = np.zeros((len(wi), 3))
    for k, (a, b) in enumerate(zip(np.asarray(wi, float), np.asarray(wo, float), strict=True)):
        si.wi = mi.Vector3f(*a)
        v = bsdf.eval(ctx, si, mi.Vector3f(*b))
        out[k] = (v[0], v[1], v[2])
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.asarray(wo)[:, 2:3] > 0, out / np.asarray(wo)[:, 2:3], 0.0)


def scene_dict(filename: str | os.PathLike, width: int, height: int, scene: Scene | None = None,
               spp: int = 16, lights: list[int] | None = None) -> dict:
    """The Mitsuba scene of the preview: unit sphere with the measured BSDF, the pinhole camera
    at (0, 0, D) looking at the origin (y up, vertical fov), and the rig's directional lights
    (``irradiance`` = the rig's radiance at normal incidence; no background light), or the
    scene's environment as an ``envmap`` emitter (hidden from the camera, as the preview's
    background is). ``lights``: indices of the rig's lights to include (default all).

    The preview's lat-long maps put u = 0.5 at -z (``u = atan2(x, -z) / 2 pi + 0.5``), Mitsuba's
    u = 0 there: the map goes to Mitsuba turned by half its width."""
    scene = scene or Scene()
    mi = import_mitsuba()
    cam = scene.camera
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 2},
        "sensor": {
            "type": "perspective",
            "fov": float(cam.fov_deg),
            "fov_axis": "y",
            "to_world": mi.ScalarTransform4f().look_at(
                origin=[0.0, 0.0, float(cam.distance)], target=[0.0, 0.0, 0.0],
                up=[0.0, 1.0, 0.0]),
            "film": {"type": "hdrfilm", "width": int(width), "height": int(height),
                     "rfilter": {"type": "box"}, "pixel_format": "rgba"},
            "sampler": {"type": "stratified", "sample_count": int(spp)},
        },
        "sphere": {"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 1.0,
                   "bsdf": {"type": "measured", "filename": str(filename)}},
    }
    env = scene.environment
    if env is not None:
        image = np.roll(np.asarray(env.image, np.float32), -env.image.shape[1] // 2, axis=1)
        d["integrator"]["hide_emitters"] = True
        d["environment"] = {"type": "envmap", "bitmap": mi.Bitmap(np.ascontiguousarray(image))}
        return d
    for i, (direction, e) in enumerate(zip(scene.lights.directions, scene.lights.radiance,
                                           strict=True)):
        if lights is not None and i not in lights:
            continue
        d[f"light_{i}"] = {"type": "directional", "direction": [float(-v) for v in direction],
                           "irradiance": {"type": "rgb", "value": [float(v) for v in e]}}
    return d


@contextlib.contextmanager
def rgl_file(measured) -> Iterator[Path]:
    """The path of an RGL tensor file of ``measured``: its own file when it is an unedited RGL
    file, else a temporary one written by the RGL writer (removed afterwards)."""
    from ..measured.rgl import RglBrdf
    from ..measured.rgl.writer import resample

    if isinstance(measured, RglBrdf) and measured.path is not None:
        yield measured.path
        return
    rgl = measured if isinstance(measured, RglBrdf) else resample(measured)
    with tempfile.TemporaryDirectory(prefix="brdf_usd_mitsuba_") as tmp:
        yield rgl.save(Path(tmp) / "measured.bsdf")


#: Samples per pixel of one adaptive pass (stratified 8 x 8: the sampler's strata matter more
#: than the pass count); passes are added until the render is converged.
PASS_SPP = 64
#: The most samples of one pass of a fixed count (a count up to it is one Mitsuba render).
FIXED_PASS_SPP = 256
#: Converged: :func:`noise` below this (4%: no grain left to see at the preview's exposure).
NOISE = 0.04
#: The most samples per pixel an adaptive render takes (a reference of its own: ``render``).
MAX_SPP = 1024


def noise(total: np.ndarray, total_sq: np.ndarray, passes: int, alpha: np.ndarray) -> float:
    """The grain left in the mean of ``passes`` pass images (their sums ``total`` and
    ``total_sq``): the 90th percentile over the sphere's pixels of each pixel's standard error
    of the mean luminance, relative to that pixel's mean or, where darker, the sphere's mean
    (dark pixels show no grain). ``inf`` before two passes."""
    covered = alpha > 0.5
    if passes < 2 or not covered.any():
        return float("inf")
    mean = total[covered] / passes
    var = np.maximum(total_sq[covered] / passes - mean**2, 0.0) * passes / (passes - 1)
    lum, se = mean.mean(axis=-1), np.sqrt(var.mean(axis=-1) / passes)
    level = np.maximum(lum, lum.mean())
    if not np.any(level > 0):
        return 0.0
    return float(np.percentile(se[level > 0] / level[level > 0], 90))


def render(measured, width: int = 256, height: int | None = None, scene: Scene | None = None,
           spp: int | None = None, *, target_noise: float = NOISE, max_spp: int = MAX_SPP,
           alpha: bool = False, desc: str = "mitsuba", info: dict | None = None) -> np.ndarray:
    """Linear radiance (H, W, 3) float32 of ``measured`` on the lookdev sphere, path traced by
    Mitsuba 3, row 0 at the top; pixels off the sphere are 0 (no background light). With
    ``alpha`` (H, W, 4): the sphere's coverage of each pixel as the fourth channel.

    ``spp`` None (the default) renders until converged: passes of :data:`PASS_SPP` samples
    (each its own seed) until the grain left (:func:`noise`: the standard error of the mean,
    relative) is below ``target_noise``, at most ``max_spp``; a number renders exactly that
    many (in passes of :data:`FIXED_PASS_SPP`). A progress bar counts the passes
    (:mod:`brdf_usd._progress`). ``info``, if given, receives the samples per pixel taken
    (``spp``, the most of any light) and the grain left (``noise``, the worst light's; None
    for a fixed count)."""
    from .._progress import bar

    height = width if height is None else height
    mi = import_mitsuba()
    scene = scene or Scene()
    groups = [None] if scene.environment is not None else list(range(len(scene.lights)))
    fixed = spp is not None
    budget = int(spp) if fixed else int(max_spp)
    step = FIXED_PASS_SPP if fixed else PASS_SPP
    sizes = [step] * (budget // step) + ([budget % step] if budget % step else [])
    n_passes = len(sizes)
    image = np.zeros((height, width, 3), np.float64)
    cover = np.zeros((height, width), np.float64)
    taken, grain = 0, None
    with rgl_file(measured) as path, bar(n_passes * len(groups), desc, "pass") as progress:
        # each light on its own (Mitsuba's emitter sampling picks one per sample), or the map
        for i in groups:
            try:
                sc = mi.load_dict(scene_dict(path, width, height, scene, sizes[0],
                                             None if i is None else [i]))
            except RuntimeError as exc:
                raise RenderError(f"{path}: Mitsuba cannot load it "
                                  f"({str(exc).splitlines()[0]})") from None
            total = np.zeros((height, width, 3), np.float64)
            total_sq = np.zeros_like(total)
            passes = samples = 0
            for k, n in enumerate(sizes):
                px = np.asarray(mi.render(sc, spp=n, seed=k), np.float64)
                total += px[..., :3] * (n / step)  # sums of step-sample means
                total_sq += px[..., :3] ** 2
                cover = px[..., 3] if px.shape[-1] > 3 else cover
                passes, samples = passes + 1, samples + n
                progress.update(1)
                if not fixed and passes >= 2:
                    err = noise(total, total_sq, passes, cover)
                    progress.set_postfix_str(f"noise {100 * err:.2f}%")
                    if err < target_noise:
                        progress.update(n_passes - passes)
                        break
            image += total * (step / samples)
            taken = max(taken, samples)
            if not fixed:
                grain = max(grain or 0.0, noise(total, total_sq, passes, cover))
    if info is not None:
        info.update(spp=taken, noise=grain)
    if alpha:
        return np.dstack([image, cover]).astype(np.float32)
    return image.astype(np.float32)


__all__ = ["EXTRA", "MAX_SPP", "NOISE", "PASS_SPP", "VARIANT", "eval_rho", "import_mitsuba",
           "load_measured", "noise", "render", "rgl_file", "scene_dict"]
