"""GLSL previews of measured, fitted and edited BRDFs (moderngl on a headless EGL context).

Nothing here creates an OpenGL context at import time; :func:`context.get_context` does on
first use and raises :class:`~brdf_usd.errors.RenderError` (saying what to install) when EGL is
unusable. Lighting is the three-light rig or an environment map (:mod:`.environment`, the
built-in studio by default for published previews) sampled with MIS. Images go through
OpenImageIO (:mod:`.images`), contact sheets and BRDF slices are in :mod:`.sheet`, the numpy
reference renderer in :mod:`.reference`; what is shaded in :mod:`.shading`.

>>> from brdf_usd.render import Renderer, Shading                     # doctest: +SKIP
>>> with Renderer(512) as r:                                          # doctest: +SKIP
...     image = r.render(Shading("edited", "ggx", fit, edited, 0.0, measured))
"""

from __future__ import annotations

from .._lazy import lazy_exports

_LAZY = {
    "Renderer": "previews", "Shading": "shading", "write_material_preview": "previews",
    "Scene": "scene", "Camera": "scene", "Lights": "scene",
    "LOOKDEV_RIG": "scene", "environment_lights": "scene", "read_environment": "scene",
    "Environment": "environment", "studio": "environment", "studio_environment": "environment",
    "default_scene": "previews",
    "get_context": "context", "egl_status": "context", "SheetRow": "sheet",
    "contact_sheet": "sheet", "slice_sheet": "sheet",
}


__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY)


__all__ = sorted(_LAZY)
