"""Preview images linked from Materials (``UsdMedia.AssetPreviewsAPI``); the renderer makes
the images (:mod:`brdf_usd.render.previews`), this module authors the link."""

from __future__ import annotations

from pathlib import Path


def link_preview(material_prim, image: str | Path) -> None:
    """Link a preview image from a Material with ``UsdMedia.AssetPreviewsAPI`` (default
    thumbnail); ``image`` as it should be authored (anchor it to the edited layer first).

    Nothing is authored when the Material already shows that image.
    """
    from pxr import Sdf, UsdMedia

    asset = str(image)
    api = UsdMedia.AssetPreviewsAPI.Apply(material_prim)
    current = api.GetDefaultThumbnails()
    if current is None or current.defaultImage.path != asset:
        api.SetDefaultThumbnails(UsdMedia.AssetPreviewsAPI.Thumbnails(Sdf.AssetPath(asset)))
