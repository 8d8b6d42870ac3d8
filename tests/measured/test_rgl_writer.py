"""The RGL writer: its parameterisation against closed forms (GGX projected area, NDF recovered
from a microfacet retro-reflection), MERL -> RGL round trips through our reader, ``usdbrdf
convert`` to .bsdf, and the re-placement of samples for edited lobes."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.cli import main
from brdf_usd.edit import edit
from brdf_usd.edit.replace import replace_edited
from brdf_usd.measured import load
from brdf_usd.measured.merl import N_BINS, MerlBrdf
from brdf_usd.measured.rgl import REQUIRED, RglBrdf, tensor_file
from brdf_usd.measured.rgl.writer import (
    LOBE_SHARE,
    MERL_NDF_RESOLUTION,
    lobe_width,
    lobe_window,
    projected_area,
    resample,
    retro_ndf,
)
from brdf_usd.measured.synthetic import synthetic_merl
from brdf_usd.models.ggx import ggx_ndf

ALPHA = 0.2
GOLD = {"diffuse": (0.05, 0.03, 0.02), "specular": (0.95, 0.64, 0.27), "roughness": 0.4,
        "coat": 0.0, "retro": False, "noise": 0.0, "holes": 0.0}
FIT = {"model": "ggx", "params": {k: GOLD[k] for k in ("diffuse", "specular", "roughness")}}


def _ggx_lambda(cos_t, alpha):
    tan2 = (1.0 - cos_t**2) / cos_t**2
    return 0.5 * (np.sqrt(1.0 + alpha**2 * tan2) - 1.0)


def _table(alpha, n=128):
    u = np.linspace(0.0, 1.0, n)
    return ggx_ndf(np.cos(u**2 * np.pi / 2), alpha)


def _directions(rng, n, max_deg=80.0):
    z = rng.uniform(np.cos(np.radians(max_deg)), 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)


@pytest.fixture(scope="module")
def gold():
    return synthetic_merl(**GOLD)[0]


@pytest.fixture(scope="module")
def gold_rgl(gold):
    return resample(gold)


def test_projected_area_is_the_ggx_closed_form():
    # sigma(w) = cos(theta) (1 + Lambda(theta)) for GGX (Heitz 2014)
    theta = np.radians([0.0, 20.0, 45.0, 70.0, 85.0])
    sigma = projected_area(_table(ALPHA, 512), theta)
    expected = np.cos(theta) * (1.0 + _ggx_lambda(np.cos(theta), ALPHA))
    np.testing.assert_allclose(sigma, expected, rtol=2e-3)


def test_retro_reflection_power_iteration_recovers_the_ndf():
    # height-correlated microfacet retro-reflection f(w, w) = F D G1 / (4 cos^2): the NDF is
    # its fixed point, whatever F
    def evaluate(wi, wo):
        c = wi[:, 2]
        g1 = 1.0 / (1.0 + _ggx_lambda(c, ALPHA))
        f = 0.7 * ggx_ndf(c, ALPHA) * g1 / (4 * c * c)
        return np.repeat(f[:, None], 3, axis=1)

    d = retro_ndf(evaluate, mix=0.0)
    u = np.linspace(0.0, 1.0, len(d))
    inside = u**2 * 90 < 80  # the NDF table far from grazing
    np.testing.assert_allclose(d[inside], _table(ALPHA)[inside], rtol=0.01)
    assert projected_area(d, np.zeros(1))[0] == pytest.approx(1.0, rel=1e-9)
    # the defensive mixture: (1 - m) D + m / pi, still normalised
    mixed = retro_ndf(evaluate, mix=0.25)
    np.testing.assert_allclose(mixed, 0.75 * d + 0.25 / np.pi, rtol=1e-3)
    assert projected_area(mixed, np.zeros(1))[0] == pytest.approx(1.0, rel=1e-9)


def test_written_file_has_every_field_mitsuba_reads(gold_rgl, tmp_path):
    path = gold_rgl.save(tmp_path / "gold.bsdf")
    back = RglBrdf.read(path)
    assert set(REQUIRED) <= set(back._fields)
    assert back._fields["rgb"].shape == (1, 24, 3, 96, 96)
    assert back._fields["vndf"].shape == (1, 24, 128, 128)
    # a MERL source's NDF has a node at each of its theta_h bin centres
    assert back._fields["ndf"].shape == back._fields["sigma"].shape == (2, MERL_NDF_RESOLUTION)
    assert back.jacobian and back.sigma[0, 0] == pytest.approx(1.0, rel=1e-5)
    # valid: measured and above the horizon; luminance is the Y of rgb (clamped, floored)
    above = back.directions[1][:, 2] > 1e-6
    assert np.array_equal(back.valid[:, 0], back.mask.ravel() & (back.factors[:, 0] > 0))
    assert back.valid[:, 0].sum() <= above.sum() and back.valid[:, 0].mean() > 0.4
    lum = np.moveaxis(back.rgb[0], 1, -1) @ [0.212671, 0.715160, 0.072169]
    np.testing.assert_allclose(back.luminance[0], lum, rtol=1e-4, atol=1e-5 * lum.max())


def test_reader_evaluates_the_written_file_close_to_the_merl_source(gold, gold_rgl):
    rng = np.random.default_rng(3)
    wi, wo = _directions(rng, 4000), _directions(rng, 4000)
    ref = gold.evaluate(wi, wo)
    ours = gold_rgl.evaluate(wi, wo)
    ok = (wo[:, 2] > 0.17) & (ref > 0).all(axis=1)
    rel = (np.abs(ours - ref) / ref)[ok]
    assert np.median(rel) < 0.005 and np.percentile(rel, 95) < 0.02
    # near-specular pairs: the lobe itself
    wi = _directions(rng, 2000, 75.0)
    wo = wi * [-1, -1, 1] + rng.normal(0, 0.05, wi.shape)
    wo[:, 2] = np.abs(wo[:, 2])
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    ref, ours = gold.evaluate(wi, wo), gold_rgl.evaluate(wi, wo)
    ok = (wo[:, 2] > 0.17) & (ref > 0).all(axis=1)
    assert np.percentile((np.abs(ours - ref) / ref)[ok], 95) < 0.02


def test_rgl_source_resamples_through_the_writer(gold_rgl):
    same = resample(gold_rgl)  # its own NDF and grid: the samples land on its own
    np.testing.assert_allclose(same.rgb, gold_rgl.rgb, rtol=1e-4, atol=1e-6 * gold_rgl.rgb.max())
    again = resample(gold_rgl, theta_i=np.linspace(0, np.pi / 2, 24), resolution=48)
    rng = np.random.default_rng(4)
    wi, wo = _directions(rng, 3000, 70.0), _directions(rng, 3000, 70.0)
    ref, out = gold_rgl.evaluate(wi, wo), again.evaluate(wi, wo)
    ok = (ref > 0).all(axis=1)
    assert np.percentile((np.abs(out - ref) / ref)[ok], 95) < 0.03


def _ggx_half_width(alpha: float) -> float:
    # D(theta) / D(0) = 1 / (cos^4 (1 + tan^2 / alpha^2)^2) = 1/2, by bisection
    from scipy.optimize import brentq

    return brentq(lambda t: np.cos(t) ** -4 * (1 + np.tan(t) ** 2 / alpha**2) ** -2 - 0.5,
                  0.0, np.pi / 2 - 1e-9)


@pytest.mark.parametrize("alpha", [0.002, 0.05, 0.3])
def test_lobe_width_is_the_ggx_half_width(alpha):
    assert lobe_width(_table(alpha, MERL_NDF_RESOLUTION)) == pytest.approx(
        _ggx_half_width(alpha), rel=0.03)
    assert lobe_width(np.ones(16)) == np.pi / 2  # no lobe: the whole hemisphere


@pytest.fixture(scope="module")
def coat():
    # a clear coat as sharp as blue-acrylic's (GGX roughness 0.04) over a blue diffuse base
    return synthetic_merl(diffuse=(0.05, 0.1, 0.4), specular=(0.04, 0.04, 0.04),
                          roughness=0.5, coat=1.0, coat_roughness=0.04, retro=False,
                          noise=0.0, holes=0.0)[0]


def _half_angles(rgl) -> np.ndarray:
    wi, wo = rgl.directions
    h = wi + wo
    return np.arccos(np.clip(h[:, 2] / np.linalg.norm(h, axis=1), -1.0, 1.0))


def test_a_sharp_lobe_gets_the_window_and_a_broad_one_keeps_the_ndf(coat, gold, gold_rgl):
    """The placement follows the lobe: a sharp coat's window (a few degrees) holds the
    :data:`LOBE_SHARE` of the samples there that placement by its NDF gave its diffuse base;
    a broad lobe's window covers the hemisphere, and its samples stay within about a degree
    of where D puts them (gold, roughness 0.4: a window of 10 radians)."""
    sharp = resample(coat)
    window = lobe_window(sharp.ndf[0])
    assert np.radians(2.0) < window < np.radians(15.0)
    by_ndf = resample(coat, lobe_share=0.0)
    inside, before = np.mean(_half_angles(sharp) < window), np.mean(_half_angles(by_ndf) < window)
    assert before < 0.25 and inside > before + 0.6 * LOBE_SHARE, (inside, before)
    assert sharp.shape == by_ndf.shape and len(sharp.to_bytes()) == len(by_ndf.to_bytes())
    assert lobe_window(gold_rgl.ndf[0]) > np.pi
    plain = resample(gold, lobe_share=0.0)
    np.testing.assert_allclose(_half_angles(gold_rgl), _half_angles(plain), atol=np.radians(1.5))


def test_a_converted_file_resamples_onto_its_own_placement(coat):
    # an RGL source with its own NDF and elevations keeps its vndf (a placement this writer
    # made by the lobe window, not by the NDF alone): the samples land on its own
    first = resample(coat)
    again = resample(first)
    np.testing.assert_array_equal(again._vndf_raw, first._vndf_raw)
    np.testing.assert_allclose(again.rgb, first.rgb, rtol=1e-4, atol=1e-6 * first.rgb.max())


def test_cli_convert_merl_to_rgl_and_refuses_spectral(gold, tmp_path, capsys):
    src = gold.save(tmp_path / "gold.binary")
    before = src.read_bytes()
    assert main(["convert", str(src), str(tmp_path / "gold.bsdf"), "--json"]) == 0
    back = load(tmp_path / "gold.bsdf")
    assert isinstance(back, RglBrdf) and src.read_bytes() == before
    # a spectral RGL file cannot be written as (nor read as) an RGB one: one line, exit 2
    fields = {n: np.zeros(1, np.float32) for n in ("theta_i", "phi_i")}
    fields["spectra"] = np.zeros((1, 2, 4, 2, 2), np.float32)
    spectral = tmp_path / "paint_spec.bsdf"
    spectral.write_bytes(tensor_file(fields))
    capsys.readouterr()
    assert main(["convert", str(spectral), str(tmp_path / "out.bsdf")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "spectral" in err
    # a black table has no lobe to place samples for: one line, exit 2, nothing written
    black = MerlBrdf(np.zeros((3, N_BINS))).save(tmp_path / "black.binary")
    assert main(["convert", str(black), str(tmp_path / "out.bsdf")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no positive retro-reflection" in err
    assert not (tmp_path / "out.bsdf").exists()


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_colour_only_edit_keeps_the_grid_exactly(gold_rgl):
    params = {"specular": (0.5, 0.6, 0.9)}
    out = replace_edited(gold_rgl, FIT, params)
    assert out.to_bytes() == edit(gold_rgl, FIT, params).to_bytes()
    for name in ("ndf", "sigma", "vndf", "theta_i"):
        f = out._fields[name]
        assert out.to_bytes()[f.offset:f.offset + f.nbytes] == \
            gold_rgl.to_bytes()[f.offset:f.offset + f.nbytes]


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_lobe_edit_replaces_the_samples_and_evaluates_to_the_edit(gold, gold_rgl):
    params = {"roughness": 0.2}
    out = replace_edited(gold_rgl, FIT, params, transfer="ratio")
    # the NDF follows the sharper lobe: a higher peak than the source's
    assert out.ndf[0, 0] > 2.5 * gold_rgl.ndf[0, 0]
    reference = edit(gold, FIT, params, transfer="ratio")  # measured + transfer on MERL
    rng = np.random.default_rng(5)
    wi = _directions(rng, 3000, 70.0)
    wo = wi * [-1, -1, 1] + rng.normal(0, 0.08, wi.shape)
    wo[:, 2] = np.abs(wo[:, 2])
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    ref, got = reference.evaluate(wi, wo), out.evaluate(wi, wo)
    old = edit(gold_rgl, FIT, params, transfer="ratio", placement="keep").evaluate(wi, wo)
    ok = (wo[:, 2] > 0.17) & (ref > 0).all(axis=1)
    rel_new = np.percentile((np.abs(got - ref) / ref)[ok], 95)
    rel_old = np.percentile((np.abs(old - ref) / ref)[ok], 95)
    assert rel_new < 0.03 and rel_new < rel_old
    # brdf_usd.edit re-places an RGL lobe edit by default: the same file
    assert edit(gold_rgl, FIT, params, transfer="ratio").to_bytes() == out.to_bytes()


def test_reciprocal_resampling_takes_the_cosine_weighted_mean_of_both_orders(gold):
    from brdf_usd.physics import reciprocity_error

    def lopsided(wi, wo):  # a measurement brighter one way than the other
        return gold.evaluate(wi, wo) * (1.0 + 0.5 * (wi[..., 2:] - wo[..., 2:]))

    plain = resample(gold, evaluate=lopsided, theta_i=np.linspace(0, np.pi / 2, 19),
                     resolution=32)
    both = resample(gold, evaluate=lopsided, theta_i=np.linspace(0, np.pi / 2, 19),
                    resolution=32, reciprocal=True)
    assert reciprocity_error(plain) > 0.05
    assert reciprocity_error(both) < 0.2 * reciprocity_error(plain)
    # at its own samples: (cos_o rho(wi, wo) + cos_i rho(wo, wi)) / (cos_i + cos_o)
    wi, wo = both.directions
    ok = both.valid[:, 0] & (wi[:, 2] > 0.2) & (wo[:, 2] > 0.2)
    zi, zo = wi[ok, 2:], wo[ok, 2:]
    want = (zo * lopsided(wi[ok], wo[ok]) + zi * lopsided(wo[ok], wi[ok])) / (zi + zo)
    got = both.coefficients[ok] / both.factors[ok]
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6 * float(want.max()))
