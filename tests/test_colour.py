"""Perceptual colour edits (brdf_usd.colour): OkLCh as colour-science defines it."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd import colour as C
from brdf_usd.errors import ParameterValueError

# Linear sRGB colours well inside the gamut, a saturated one, greys and black.
MILD = np.array([[0.5, 0.4, 0.3], [0.2, 0.3, 0.45], [0.35, 0.5, 0.3], [0.6, 0.55, 0.62]])
GOLD = np.array([0.95, 0.64, 0.27])
GREYS = np.array([[0.0, 0.0, 0.0], [0.04, 0.04, 0.04], [0.5, 0.5, 0.5], [1.0, 1.0, 1.0]])


def oklab_reference(rgb):
    """Oklab from Ottosson's published linear-sRGB matrices (independent of colour-science)."""
    m1 = np.array([
        [0.4122214708, 0.5363325363, 0.0514459929],
        [0.2119034982, 0.6806995451, 0.1073969566],
        [0.0883024619, 0.2817188376, 0.6299787005],
    ])
    m2 = np.array([
        [0.2104542553, 0.7936177850, -0.0040720468],
        [1.9779984951, -2.4285922050, 0.4505937099],
        [0.0259040371, 0.7827717662, -0.8086757660],
    ])
    return np.cbrt(np.asarray(rgb) @ m1.T) @ m2.T


def colour_science_srgb():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # colour-science warns about optional plotting deps
        import colour
    cs = colour.RGB_COLOURSPACES["sRGB"].copy()
    cs.use_derived_transformation_matrices(True)
    return colour, cs


def test_the_conversion_is_colour_sciences():
    # our matrices are colour-science's, and so is the whole path, both ways (to rounding)
    colour, cs = colour_science_srgb()
    assert np.array_equal(C.OKLAB_XYZ_TO_LMS, colour.models.oklab.MATRIX_1_XYZ_TO_LMS)
    assert np.array_equal(C.OKLAB_LMS_TO_LAB, colour.models.oklab.MATRIX_2_LMS_TO_LAB)
    npm = C.normalised_primary_matrix(C.SRGB_PRIMARIES, C.D65)
    assert np.allclose(npm, cs.matrix_RGB_to_XYZ, rtol=0, atol=1e-15)
    rng = np.random.default_rng(7)
    rgb = rng.uniform(-0.2, 1.5, (500, 3))  # out of gamut and negative too
    lab = np.asarray(colour.XYZ_to_Oklab(colour.RGB_to_XYZ(rgb, cs, apply_cctf_decoding=False)))
    *_, shear = C._space()
    lab[:, 1:] -= lab[:, :1] * shear
    ours = C.rgb_to_lch(rgb)
    assert np.allclose(ours[:, 0], lab[:, 0], rtol=0, atol=1e-12)
    assert np.allclose(ours[:, 1], np.hypot(lab[:, 1], lab[:, 2]), rtol=0, atol=1e-12)
    lch = np.stack([rng.uniform(0, 1, 500), rng.uniform(0, 0.3, 500), rng.uniform(0, 360, 500)], -1)
    h = np.radians(lch[:, 2])
    back = np.stack([lch[:, 0], lch[:, 1] * np.cos(h), lch[:, 1] * np.sin(h)], -1)
    back[:, 1:] += back[:, :1] * shear
    ref = colour.XYZ_to_RGB(colour.Oklab_to_XYZ(back), cs, apply_cctf_encoding=False)
    assert np.allclose(C.lch_to_rgb(lch), ref, rtol=0, atol=1e-12)


def test_a_colour_edit_does_not_import_colour_science():
    # importing colour-science costs most of a second in every process that edits a colour
    import subprocess
    import sys

    code = ("import sys; from brdf_usd import colour as C; C.adjust([0.9, 0.6, 0.2], hue=60.0); "
            "C.lightness_range(); print('colour' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_lightness_and_hue_agree_with_ottossons_oklab():
    lch = C.rgb_to_lch(MILD)
    ref = oklab_reference(MILD)
    assert np.allclose(lch[:, 0], ref[:, 0], atol=2e-4)
    ref_h = np.degrees(np.arctan2(ref[:, 2], ref[:, 1])) % 360
    assert np.allclose(lch[:, 2], ref_h, atol=0.5)


def test_greys_have_zero_chroma_and_round_trip():
    lch = C.rgb_to_lch(GREYS)
    assert np.all(lch[:, 1] < 1e-12)
    assert np.all(lch[:, 2] == 0.0)
    assert np.allclose(C.lch_to_rgb(lch), GREYS, atol=1e-14)
    assert np.allclose(C.lch_to_rgb(C.rgb_to_lch(MILD)), MILD, atol=1e-14)


@pytest.mark.parametrize("degrees", [30.0, 90.0, 180.0, -120.0])
def test_hue_rotation_keeps_lightness_and_chroma(degrees):
    before = C.rgb_to_lch(MILD)
    after = C.rgb_to_lch(C.hue_rotate(MILD, degrees))
    assert np.allclose(after[:, 0], before[:, 0], atol=1e-9)
    assert np.allclose(after[:, 1], before[:, 1], atol=1e-9)
    turn = (after[:, 2] - before[:, 2] - degrees + 180.0) % 360.0 - 180.0
    assert np.allclose(turn, 0.0, atol=1e-7)


def test_out_of_gamut_rotation_keeps_lightness_and_hue_and_stays_in_bounds():
    # The headline edit: rotate the hue of a gold specular colour far out of the sRGB gamut.
    src = C.rgb_to_lch(GOLD)
    rgb = C.hue_rotate(GOLD, 150.0)
    assert np.all((rgb >= 0.0) & (rgb <= 1.0))
    got = C.rgb_to_lch(rgb)
    assert abs(got[0] - src[0]) < 1e-9
    assert abs((got[2] - src[2] - 150.0 + 180.0) % 360.0 - 180.0) < 1e-6
    assert got[1] < src[1]  # chroma gave way
    # ... and is the largest chroma still inside: a little more leaves the gamut.
    more = C.lch_to_rgb([got[0], got[1] + 1e-6, got[2]])
    assert np.any((more < 0.0) | (more > 1.0))
    unmapped = C.hue_rotate(GOLD, 150.0, gamut="none")
    assert np.any((unmapped < 0.0) | (unmapped > 1.0))
    clipped = C.hue_rotate(GOLD, 150.0, gamut="clip")
    assert np.array_equal(clipped, np.clip(unmapped, 0.0, 1.0))


def test_full_turn_is_identity_and_rotations_round_trip():
    assert np.allclose(C.hue_rotate(MILD, 360.0), MILD, atol=1e-12)
    assert np.allclose(C.hue_rotate(GOLD, 360.0), GOLD, atol=1e-12)
    for a in (25.0, 100.0, -70.0):
        back = C.hue_rotate(C.hue_rotate(MILD, a), -a)
        assert np.allclose(back, MILD, atol=1e-12)


def test_saturation_on_greys_and_to_grey():
    # Greys stay grey under any hue rotation or lightness change.
    for rgb in (C.hue_rotate(GREYS, 77.0), C.adjust(GREYS[1:3], lightness=0.1)):
        assert np.allclose(rgb, rgb[..., :1], atol=1e-12)
    # Removing all chroma gives the grey of the same lightness.
    grey = C.adjust(MILD, saturation=-1.0)
    assert np.allclose(grey, grey[:, :1], atol=1e-12)
    assert np.allclose(C.rgb_to_lch(grey)[:, 0], C.rgb_to_lch(MILD)[:, 0], atol=1e-12)
    # Saturation offsets change chroma by exactly that much.
    more = C.rgb_to_lch(C.adjust(MILD, saturation=0.02))
    assert np.allclose(more[:, 1], C.rgb_to_lch(MILD)[:, 1] + 0.02, atol=1e-10)


def test_lightness_offset_and_clip_to_white():
    up = C.rgb_to_lch(C.adjust(MILD, lightness=0.05))
    assert np.allclose(up[:, 0], C.rgb_to_lch(MILD)[:, 0] + 0.05, atol=1e-10)
    white = C.adjust(MILD, lightness=1.0)
    assert np.allclose(white, 1.0, atol=1e-9)
    lo, hi = C.lightness_range((0.0, 1.0))
    assert lo == 0.0 and abs(hi - 1.0) < 1e-5


@pytest.mark.parametrize("src, dst", [
    (MILD[0], MILD[1]), (GOLD, MILD[2]), (GREYS[2], MILD[3]), (MILD[1], GREYS[1]),
    (GREYS[0], MILD[0]),
])
def test_hsl_offsets_round_trip(src, dst):
    dh, ds, dl = C.hsl_offsets(src, dst)
    assert all(isinstance(v, float) for v in (dh, ds, dl))
    assert -180.0 < dh <= 180.0
    assert np.allclose(C.adjust(src, dh, ds, dl), dst, atol=1e-10)


def test_hsl_offsets_broadcast_and_nd_input():
    a = np.broadcast_to(MILD, (2, 4, 3))
    b = C.hue_rotate(a, 40.0)
    dh, ds, dl = C.hsl_offsets(a, b)
    assert dh.shape == (2, 4)
    assert np.allclose(dh, 40.0, atol=1e-7) and np.allclose(ds, 0, atol=1e-9)
    assert np.allclose(C.adjust(a, dh, ds, dl), b, atol=1e-10)


def test_nan_propagates():
    out = C.hue_rotate(np.array([[np.nan, 0.2, 0.3], [0.5, 0.4, 0.3]]), 30.0)
    assert np.all(np.isnan(out[0]))
    assert np.all(np.isfinite(out[1]))


def test_bad_gamut_mode_and_bounds():
    with pytest.raises(ParameterValueError, match="'map', 'clip' or 'none'"):
        C.adjust(MILD, hue=10, gamut="squash")
    with pytest.raises(ParameterValueError, match="bounds"):
        C.adjust(MILD, hue=10, bounds=(1.0, 0.0))
