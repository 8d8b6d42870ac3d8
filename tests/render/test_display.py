"""The one display colour path (render/images.py, OCIO through OpenImageIO) against the sRGB
standard and colour-science, and PNG bytes through OpenImageIO."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.colour import REC709_LUMINANCE, luminance
from brdf_usd.render.images import from_display, png_bytes, read_image, to_display


def _iec_encode(v):  # IEC 61966-2-1, worked by hand
    v = np.asarray(v, np.float64)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)


def test_to_display_is_the_srgb_encoding_and_from_display_its_inverse():
    v = np.linspace(0.0, 1.0, 257)
    rgb = np.stack([v, v[::-1], v * 0.5], -1).reshape(1, -1, 3)
    got = to_display(rgb).astype(np.int64)
    want = np.round(_iec_encode(rgb) * 255).astype(np.int64)
    assert np.abs(got - want).max() <= 1  # 8 bits: one code value at most
    np.testing.assert_allclose(from_display(_iec_encode(rgb)), rgb, atol=5e-5)  # OCIO float32


def test_luminance_weights_are_rec709s_as_colour_science_derives_them():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
    cs = colour.RGB_COLOURSPACES["ITU-R BT.709"]
    np.testing.assert_allclose(REC709_LUMINANCE, cs.matrix_RGB_to_XYZ[1], atol=5e-5)
    assert REC709_LUMINANCE.sum() == pytest.approx(1.0)
    assert luminance(np.ones((2, 3))) == pytest.approx([1.0, 1.0])


def test_png_bytes_round_trip_through_openimageio(tmp_path):
    px = np.random.default_rng(3).integers(0, 256, (24, 40, 3)).astype(np.uint8)
    data = png_bytes(px)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    path = tmp_path / "x.png"
    path.write_bytes(data)
    back, _meta = read_image(path)
    back = np.asarray(back)
    scale = 255 if back.dtype != np.uint8 else 1
    np.testing.assert_array_equal(np.round(back[..., :3] * scale).astype(np.uint8), px)


def test_the_editor_swatch_is_the_display_path():
    from brdf_usd.editor.previews import srgb_hex

    assert srgb_hex((0.0, 1.0, 0.21404114)) == "#00ff80"
    assert srgb_hex((2.0, -1.0, float("nan"))) == "#ff0000"
