"""``usdbrdf interpolate STAGE``: a new Material referencing both sources, published like any
other; MERL with RGL through the MERL grid."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.library.test_large_edit import _by_hand, cli

GLOSSY, SATIN = "/World/Looks/glossy", "/World/Looks/satin"


@pytest.fixture
def stage(measured_dir, tmp_path):
    from brdf_usd.usd.build import build_demo_asset
    from brdf_usd.usd.ops import fit_stage

    path = build_demo_asset(tmp_path / "shot", {n: measured_dir / f"{n}.binary"
                                                for n in ("satin", "glossy")})
    fit_stage(path)
    return path


def _published(stage, prim):
    from brdf_usd.measured import load
    from brdf_usd.usd.stage import get_material, open_stage

    held = open_stage(stage)
    return load(get_material(held, prim).prim.GetAttribute(
        "brdf:published:file").Get().resolvedPath)


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_interpolated_material_publishes_the_weighted_edits_of_both(stage):
    from brdf_usd.edit.interpolate import interpolation_weights
    from brdf_usd.usd import author as A
    from brdf_usd.usd.stage import get_material, open_stage

    code, out, err = cli("interpolate", stage, "--material", SATIN, "--material", GLOSSY,
                         "-t", "0.3", "--name", "satin_glossy", "--json")
    assert code == 0, err
    rec = json.loads(out)
    held = open_stage(stage)
    a, b = (get_material(held, p) for p in (SATIN, GLOSSY))
    fa, fb = A.read_fit(a.prim, "ggx"), A.read_fit(b.prim, "ggx")
    p_i, w1, w2 = interpolation_weights("ggx", fa.params, fb.params, 0.3)
    assert rec["weights"] == pytest.approx([w1, w2], rel=1e-12) and 0 < w2 < w1
    new = get_material(held, "/World/Looks/satin_glossy")  # a measured material like others
    assert [str(p) for p in new.prim.GetRelationship("brdf:interpolate:sources").GetTargets()] \
        == [SATIN, GLOSSY]
    assert new.file == a.file
    code, _, err = cli("publish", stage)
    assert code == 0, err
    got = _published(stage, "/World/Looks/satin_glossy")
    want = _by_hand([a.file, b.file], [fa.params, fb.params], [fa.error, fb.error], p_i,
                    [w1, w2])
    ok = got.valid
    np.testing.assert_allclose(got.coefficients[ok], want[ok], rtol=1e-6, atol=1e-9)
    # B re-measured: the interpolation names it and nothing is published
    from tests.library.conftest import write_material

    write_material(b.file, 11, 0.2, (0.9, 0.6, 0.2))
    cli("fit", stage)
    code, _, err = cli("publish", stage)
    assert code == 2 and GLOSSY in err and "re-measured" in err, err


@pytest.mark.slow
@pytest.mark.realdata
def test_merl_with_rgl_goes_through_the_merl_grid(measured_dir, rgl_dir, tmp_path):
    from brdf_usd.measured import load
    from brdf_usd.measured.convert import to_merl
    from brdf_usd.usd import author as A
    from brdf_usd.usd.build import build_demo_asset
    from brdf_usd.usd.ops import fit_stage
    from brdf_usd.usd.stage import get_material, open_stage

    rgl = rgl_dir / "chm_orange_rgb.bsdf"  # a real RGL measurement, another sampling
    stage = build_demo_asset(tmp_path / "shot", {"satin": measured_dir / "satin.binary",
                                                 "flat": rgl})
    fit_stage(stage)
    code, out, err = cli("interpolate", stage, "--material", SATIN, "--material",
                         "/World/Looks/flat", "-t", "0.5", "--name", "mix", "--json")
    assert code == 0, err
    rec = json.loads(out)
    code, _, err = cli("publish", stage)
    assert code == 0, err
    got = _published(stage, "/World/Looks/mix")
    assert got.format == "merl"
    held = open_stage(stage)
    a, b = (get_material(held, p) for p in (SATIN, "/World/Looks/flat"))
    fa, fb = A.read_fit(a.prim, "ggx"), A.read_fit(b.prim, "ggx")
    from brdf_usd.edit import EditSession

    p_i = rec["interpolated"]
    ea = EditSession(load(a.file), "ggx", fa.params, prepare=False, transfer="auto",
                     fit_error=fa.error).apply(p_i, 0.0)
    eb = EditSession(to_merl(load(b.file)), "ggx", fb.params, prepare=False, transfer="auto",
                     fit_error=fb.error).apply(p_i, 0.0)
    w1, w2 = rec["weights"]
    both = ea.valid & eb.valid
    want = w1 * ea.coefficients + w2 * eb.coefficients
    np.testing.assert_allclose(got.coefficients[both], want[both], rtol=1e-6, atol=1e-9)


@pytest.mark.slow
@pytest.mark.realdata
def test_two_rgl_files_sampled_differently_interpolate_on_the_merl_grid(rgl_dir, tmp_path):
    from brdf_usd.measured import load
    from brdf_usd.measured.convert import to_merl

    a, b = rgl_dir / "irid_flake_paint1_rgb.bsdf", rgl_dir / "irid_flake_paint1_fine_rgb.bsdf"
    if not (a.is_file() and b.is_file()):
        pytest.skip(f"real data not available: {a} or {b} is absent")
    out = tmp_path / "mix.binary"
    code, text, err = cli("interpolate", a, b, "-t", "0", "-o", out, "--json")
    assert code == 0, err
    assert json.loads(text)["resampled_to_merl"] is True
    got = load(out)  # t = 0: A itself, on the MERL grid
    assert got.format == "merl"
    np.testing.assert_array_equal(got.coefficients, to_merl(load(a)).coefficients)
