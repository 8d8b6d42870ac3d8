"""The numpy reference renderer: the same picture as the GLSL one, in float64.

Same :class:`~brdf_usd.render.scene.Camera` rays, sphere hits and local frames, the same
:class:`~brdf_usd.render.scene.Lights`, and the BRDF from the package's own numpy code
(models' ``evaluate``, the measured format's ``evaluate``, the edit formula) through
:meth:`~brdf_usd.render.previews.Shading.evaluate`. Tests compare every pixel with the GPU's;
``usdbrdf bench`` uses it as the baseline.
"""

from __future__ import annotations

import numpy as np

from .previews import MAX_LIGHTS
from .scene import Lights, Scene, environment_lights, geometry
from .shading import Shading

#: Lights that stand for a scene's environment in the reference (stratified light sampling).
ENV_REFERENCE_LIGHTS = 4096


def render(
    shading: Shading,
    width: int,
    height: int | None = None,
    scene: Scene | None = None,
    lights: Lights | None = None,
) -> np.ndarray:
    """Linear float64 (H, W, 4), row 0 at the top: radiance and coverage (alpha).

    Background pixels hold ``scene.background`` with alpha 0; sphere pixels
    sum_l rho(wi_l, wo) E_l max(cos_i, 0) with alpha 1. A scene's environment becomes
    ``ENV_REFERENCE_LIGHTS`` importance-sampled lights (:func:`.scene.environment_lights`): the
    same integral as the renderer's MIS estimate by another estimator, noisy for sharp lobes.
    """
    height = width if height is None else height
    scene = scene or Scene()
    if lights is None and scene.environment is not None:
        lights = environment_lights(scene.environment.image, ENV_REFERENCE_LIGHTS)
    lights = scene.lights if lights is None else lights
    g = geometry(scene.camera, width, height)
    total = np.zeros((g.wo.shape[0], 3))
    for batch in lights.batches(MAX_LIGHTS):  # bounded memory: (M, 16, 3) at a time
        wi = g.local(batch.directions)
        wo = np.broadcast_to(g.wo[:, None, :], wi.shape)
        cos = wi[..., 2]
        rho = shading.evaluate(wi, wo)
        lit = np.where((cos > 0)[..., None], rho * batch.radiance[None] * cos[..., None], 0.0)
        total += lit.sum(axis=1)
    img = np.empty((height, width, 4))
    img[..., :3] = scene.background
    img[..., 3] = 0.0
    img[g.hit, :3] = total
    img[g.hit, 3] = 1.0
    return img
