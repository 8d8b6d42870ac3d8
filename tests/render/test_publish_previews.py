"""Previews for publish: content-addressed files, linked with UsdMedia.AssetPreviewsAPI."""

from __future__ import annotations

import numpy as np

from brdf_usd.render import images, reference
from brdf_usd.render.previews import Renderer, Shading, default_scene, write_material_preview
from brdf_usd.render.scene import Scene
from brdf_usd.usd.previews import link_preview


def test_write_material_preview_into_a_folder(gl, tmp_path, analytic_table):
    table = tmp_path / "gold.binary"
    analytic_table.save(table)
    png = write_material_preview(table, tmp_path, "gold", size=32, scene=Scene())
    assert png.parent == tmp_path and png.name.startswith("gold.preview.")
    exr = png.with_suffix(".exr")
    px, attrs = images.read_image(exr)
    assert attrs["brdf_usd:material"] == "gold" and attrs["brdf_usd:shade"] == "measured"
    ref = reference.render(Shading("measured", measured=analytic_table), 32)
    np.testing.assert_allclose(px, ref, rtol=1e-3, atol=1e-6)
    # Publishing again with no change writes nothing new; a change makes a new name.
    mtime = png.stat().st_mtime_ns
    assert write_material_preview(table, tmp_path, "gold", size=32, scene=Scene()) == png
    assert png.stat().st_mtime_ns == mtime
    other = write_material_preview(table, tmp_path, "gold", size=32, exposure=1.0,
                                   scene=Scene())
    assert other != png and other.is_file()


def test_published_previews_default_to_the_studio(gl, tmp_path, analytic_table):
    """No scene: the built-in studio environment (MIS), another name than the rig's."""
    png = write_material_preview(analytic_table, tmp_path, "m", size=24)
    px, _ = images.read_image(png.with_suffix(".exr"))
    with Renderer(24, scene=default_scene()) as r:
        want = r.render(Shading("measured", measured=analytic_table))
    np.testing.assert_allclose(px, want, rtol=1e-6, atol=1e-7)
    rig = write_material_preview(analytic_table, tmp_path, "m", size=24, scene=Scene())
    assert rig != png


def test_edited_preview_to_a_path(gl, tmp_path, analytic_table):
    fit = {"diffuse": (0.3, 0.1, 0.05), "specular": (0.25, 0.3, 0.35), "roughness": 0.33}
    edit = {**fit, "roughness": 0.2}
    out = write_material_preview(analytic_table, tmp_path / "e.png", "m", model="ggx",
                                 fit_params=fit, edited_params=edit, blend=0.25, size=16,
                                 scene=Scene())
    assert out == tmp_path / "e.png"
    px, attrs = images.read_image(out.with_suffix(".exr"))
    assert attrs["brdf_usd:shade"] == "edited"
    ref = reference.render(Shading("edited", "ggx", fit, edit, 0.25, analytic_table), 16)
    np.testing.assert_allclose(px, ref, rtol=1e-3, atol=1e-6)


def test_link_preview(tmp_path):
    from pxr import Usd, UsdMedia, UsdShade

    stage = Usd.Stage.CreateNew(str(tmp_path / "s.usda"))
    prim = UsdShade.Material.Define(stage, "/Looks/gold").GetPrim()
    link_preview(prim, "./previews/gold.png")
    stage.GetRootLayer().Save()
    reopened = Usd.Stage.Open(str(tmp_path / "s.usda"))
    again = reopened.GetPrimAtPath("/Looks/gold")
    assert again.HasAPI(UsdMedia.AssetPreviewsAPI)
    thumbs = UsdMedia.AssetPreviewsAPI(again).GetDefaultThumbnails()
    assert thumbs.defaultImage.path == "./previews/gold.png"
