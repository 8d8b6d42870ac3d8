"""USD side of brdf_usd: the codeless schemas, stage discovery, fit/edit authoring in the edits
layer, publish (collect -> validate -> extract -> integrate), MaterialX/UsdPreviewSurface
fallbacks, and the stage commands of the CLI. Modules load lazily; ``pxr`` is only imported by
:func:`brdf_usd.usd.schema.register` (``pxr.Plug``) until a stage is used.
"""
