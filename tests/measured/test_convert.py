"""Format conversion: RGL -> MERL resampling against the RGL reconstruction, re-saves, the
``usdbrdf convert`` command (in-process and as a subprocess), bad input, no partial output."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import brdf_usd
from brdf_usd.cli import main
from brdf_usd.errors import FormatError, OutputError, UnknownFormatError
from brdf_usd.measured.convert import convert, to_merl
from brdf_usd.measured.coordinates import half_diff_from_directions
from brdf_usd.measured.merl import N_BINS, MerlBrdf, bin_directions
from brdf_usd.measured.rgl import LUMINANCE_WEIGHTS, RglBrdf


def unit(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)


def random_pairs(n, max_deg, seed=0):
    rng = np.random.default_rng(seed)
    c = np.cos(np.radians(max_deg))
    wi = unit(np.arccos(rng.uniform(c, 1, n)), rng.uniform(-np.pi, np.pi, n))
    wo = unit(np.arccos(rng.uniform(c, 1, n)), rng.uniform(-np.pi, np.pi, n))
    return wi, wo


@pytest.fixture(scope="module")
def orange(rgl_dir):
    return RglBrdf.read(rgl_dir / "chm_orange_rgb.bsdf")


@pytest.fixture(scope="module")
def orange_merl(orange):
    return to_merl(orange)


def test_resampled_bins_hold_the_rgl_values_at_their_centres(orange, orange_merl):
    wi, wo = bin_directions()
    rng = np.random.default_rng(5)
    idx = rng.integers(0, N_BINS, 5000)
    rho, measured = orange.evaluate_measured(wi[idx], wo[idx])
    assert np.array_equal(orange_merl.valid[idx, 0], measured)
    got = orange_merl.evaluate(wi[idx], wo[idx], interpolation="nearest")
    np.testing.assert_allclose(got[measured], rho[measured], rtol=1e-12, atol=1e-12)
    # below the horizon (or outside the measured domain) -> unmeasured, raw -1
    below = wo[:, 2] <= 0
    assert (orange_merl.raw[:, below] == -1.0).all()
    assert 0.6 < orange_merl.valid[:, 0].mean() < 0.8


def test_merl_evaluate_agrees_with_rgl_evaluate_away_from_grazing(orange, orange_merl):
    # MERL folds phi_d by reciprocity: a pair with phi_d in [pi, 2 pi) reads the bin of the
    # swapped pair, so compare against the RGL value of that configuration. Tolerance: L1
    # difference of the luminance below 6% of its total for directions within 60 deg (the MERL
    # grid interpolates trilinearly across chm_orange's sharp specular peak; measured 2.8%).
    wi, wo = random_pairs(20000, 60.0)
    _, _, _, phi_d = half_diff_from_directions(wi, wo)
    swap = (phi_d < 0)[:, None]
    want = np.where(swap, orange.evaluate(wo, wi), orange.evaluate(wi, wo)) @ LUMINANCE_WEIGHTS
    got = orange_merl.evaluate(wi, wo) @ LUMINANCE_WEIGHTS
    assert np.abs(got - want).sum() / want.sum() < 0.06
    assert np.corrcoef(np.log(got + 1e-6), np.log(want + 1e-6))[0, 1] > 0.95  # measured 0.966


def test_a_smooth_material_converts_within_one_percent(rgl_dir):
    m = RglBrdf.read(rgl_dir / "aurora_white_rgb.bsdf")
    merl = to_merl(m)
    wi, wo = random_pairs(5000, 60.0, seed=2)
    _, _, _, phi_d = half_diff_from_directions(wi, wo)
    want = np.where((phi_d < 0)[:, None], m.evaluate(wo, wi), m.evaluate(wi, wo))
    got = merl.evaluate(wi, wo)
    assert np.abs(got - want).sum() / want.sum() < 0.01  # measured 0.2%


def test_convert_files_and_re_saves(rgl_dir, orange_merl, tmp_path):
    src = rgl_dir / "chm_orange_rgb.bsdf"
    out = tmp_path / "orange.binary"
    info = convert(src, out)
    assert info["input_format"] == "rgl" and info["output_format"] == "merl"
    assert info["resampled"] and info["coefficients"] == N_BINS
    assert out.read_bytes() == orange_merl.to_bytes()
    again = brdf_usd.load(out)
    assert isinstance(again, MerlBrdf)
    # MERL -> MERL re-saves the same bytes; RGL -> RGL the same file (same sampling)
    info = convert(out, tmp_path / "copy.merl")
    assert not info["resampled"] and (tmp_path / "copy.merl").read_bytes() == out.read_bytes()
    convert(src, tmp_path / "copy.bsdf")
    assert (tmp_path / "copy.bsdf").read_bytes() == src.read_bytes()


def test_edited_rgl_re_saves_as_rgl(orange, tmp_path):
    edited = orange.replace(orange.coefficients * 0.5)
    p = edited.save(tmp_path / "edited.bsdf")
    convert(p, tmp_path / "edited2.bsdf")
    assert (tmp_path / "edited2.bsdf").read_bytes() == edited.to_bytes()


def test_bad_conversions_raise_and_write_nothing(tmp_path):
    merl = MerlBrdf(np.full((3, N_BINS), 1500.0))
    src = merl.save(tmp_path / "grey.binary")
    with pytest.raises(UnknownFormatError, match=r"'\.exr'; valid output extensions"):
        convert(src, tmp_path / "grey.exr")
    with pytest.raises(OutputError, match="is the input file"):
        convert(src, src)
    with pytest.raises(FormatError, match="no such file"):
        convert(tmp_path / "missing.binary", tmp_path / "out.binary")
    bad = tmp_path / "bad.bsdf"
    bad.write_bytes(b"tensor_file\0\x01\x00")
    with pytest.raises(FormatError, match=r"bad\.bsdf: truncated"):
        convert(bad, tmp_path / "out.binary")
    with pytest.raises(OutputError, match="does not exist"):
        convert(src, tmp_path / "no" / "such" / "out.binary")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.bsdf", "grey.binary"]
    assert src.read_bytes() == merl.to_bytes()


def test_cli_convert_in_process(tmp_path, capsys):
    merl = MerlBrdf(np.full((3, N_BINS), 750.0))
    src = merl.save(tmp_path / "grey.binary")
    assert main(["convert", str(src), str(tmp_path / "out.binary"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["output_format"] == "merl" and info["measured_fraction"] == 1.0
    assert main(["convert", str(src), str(tmp_path / "out.exr")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usdbrdf: error: ") and err.count("\n") == 1
    assert main(["convert", "--help"]) == 0
    assert "Examples:" in capsys.readouterr().out


def test_cli_convert_as_a_subprocess(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", "from brdf_usd.cli import run; run()", "convert",
         str(tmp_path / "missing.bsdf"), str(tmp_path / "out.binary")],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"usdbrdf: error: {tmp_path / 'missing.bsdf'}: no such file"
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out.binary").exists()
