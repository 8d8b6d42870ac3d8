"""Images through OpenImageIO: EXR master with metadata, sRGB PNG, exposure, labels."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.errors import OutputError
from brdf_usd.render import images


def srgb_encode(x):
    """IEC 61966-2-1, worked by hand (the independent side of the OCIO conversion)."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def test_exr_master_round_trip_with_metadata(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 40, size=(12, 10, 4)).astype(np.float32)
    meta = {"material": "/Looks/gold", "model": "ggx",
            "params": {"roughness": 0.25, "specular": (0.9, 0.6, 0.2)}, "blend": 0.5}
    path = images.write_exr(tmp_path / "a.exr", img, meta)
    px, attrs = images.read_image(path)
    np.testing.assert_array_equal(px, img)  # float EXR: bit exact
    assert attrs["brdf_usd:material"] == "/Looks/gold"
    assert attrs["brdf_usd:model"] == "ggx"
    assert attrs["brdf_usd:params"] == '{"roughness": 0.25, "specular": [0.9, 0.6, 0.2]}'
    assert attrs["brdf_usd:blend"] == 0.5
    assert "lin_rec709" in attrs["oiio:ColorSpace"]
    assert [p.name for p in tmp_path.iterdir()] == ["a.exr"]  # no temporary left


def test_png_is_srgb_of_the_exposed_linear_image(tmp_path):
    v = np.linspace(0.0, 1.2, 64, dtype=np.float32)
    img = np.stack([v, v * 0.5, v * 0.1], -1)[None].repeat(3, 0)
    for ev in (0.0, 1.0, -2.0):
        png, exr = images.write_image_pair(tmp_path / "p.png", img, ev, {"material": "m"})
        got, attrs = images.read_image(png)
        want = np.round(srgb_encode(img * 2.0**ev) * 255) / 255
        assert np.abs(got - want).max() <= 1.0 / 255 + 1e-6
        assert float(attrs["brdf_usd:exposure"]) == ev
        linear, _ = images.read_image(exr)
        np.testing.assert_array_equal(linear, img)  # the master is not exposed


def test_unwritable_folder_is_named(tmp_path):
    with pytest.raises(OutputError, match="missing"):
        images.write_exr(tmp_path / "missing" / "a.exr", np.zeros((2, 2, 3)))


@pytest.mark.parametrize("bitmap", [False, True])
def test_labels_draw_text(bitmap):
    img = np.zeros((20, 90, 3), np.float32)
    out = images.draw_text(img, 3, 3, "Gold 0.25", 12, (1.0, 0.5, 0.0), bitmap=bitmap)
    ink = out[..., 0] > 0.5
    assert 20 < ink.sum() < 0.5 * ink.size
    ys, xs = np.nonzero(ink)
    assert xs.min() >= 3 and ys.min() >= 2 and ys.max() <= 17
    np.testing.assert_allclose(out[ink][:, 1] / out[ink][:, 0], 0.5, atol=0.02)
    assert np.all(img == 0)  # input untouched


def test_bitmap_font_glyphs():
    m = images.bitmap_text("H1", 1)
    assert m.shape == (5, 7)
    np.testing.assert_array_equal(m[:, :3], [[1, 0, 1], [1, 0, 1], [1, 1, 1], [1, 0, 1],
                                             [1, 0, 1]])
    assert images.bitmap_text("h1", 2).shape == (10, 14)
