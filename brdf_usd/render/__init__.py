"""GLSL previews of measured, fitted and edited BRDFs (moderngl on a headless EGL context).

Nothing here creates an OpenGL context at import time; :func:`context.get_context` does on
first use and raises :class:`~brdf_usd.errors.RenderError` (saying what to install) when EGL is
unusable. Images go through OpenImageIO (:mod:`.images`), contact sheets and BRDF slices are
in :mod:`.sheet`.
"""
