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
                     "rfilter": {"type": "box"}, "pixel_format": "rgb"},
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


def render(measured, width: int = 256, height: int | None = None, scene: Scene | None = None,
           spp: int = 16) -> np.ndarray:
    """Linear radiance (H, W, 3) float32 of ``measured`` on the lookdev sphere, path traced by
    Mitsuba 3, row 0 at the top; pixels off the sphere are 0 (no background light)."""
    height = width if height is None else height
    mi = import_mitsuba()
    scene = scene or Scene()
    total = np.zeros((height, width, 3), np.float64)
    with rgl_file(measured) as path:
        # each light on its own (Mitsuba's emitter sampling picks one per sample), or the map
        for i in ([None] if scene.environment is not None else range(len(scene.lights))):
            try:
                sc = mi.load_dict(scene_dict(path, width, height, scene, spp,
                                             None if i is None else [i]))
            except RuntimeError as exc:
                raise RenderError(f"{path}: Mitsuba cannot load it "
                                  f"({str(exc).splitlines()[0]})") from None
            total += np.asarray(mi.render(sc, spp=spp), np.float64)[..., :3]
    return total.astype(np.float32)


__all__ = ["EXTRA", "VARIANT", "eval_rho", "import_mitsuba", "load_measured", "render",
           "rgl_file", "scene_dict"]
