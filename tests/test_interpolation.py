"""The parameter space (distances, lerp, t) and interpolation through the fits (method 5); the
library's own tests are tests/library."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from brdf_usd.database import distance, interpolate, interpolation_weights, lerp_params
from brdf_usd.errors import BrdfUsdError, ParameterValueError, UnknownParameterError
from brdf_usd.files import sha256_file
from brdf_usd.fit import fit
from brdf_usd.measured import load
from brdf_usd.measured.synthetic import synthetic_merl

PRESETS = ("gold", "red_plastic", "blue_satin")


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    """name -> (path, MerlBrdf as read back, its GGX log fit)."""
    folder = tmp_path_factory.mktemp("src")
    out = {}
    for i, name in enumerate(PRESETS):
        table, _ = synthetic_merl(seed=i, preset=name, noise=0.005)
        path = table.save(folder / f"{name}.binary")
        m = load(path)
        out[name] = (path, m, fit(m, "ggx"))
    return out


# -- parameter space ------------------------------------------------------------------------


def test_log_distance_is_scale_invariant_and_normalised_by_bounds():
    d1 = distance("ggx", {"roughness": 0.1}, {"roughness": 0.2}, ["roughness"])
    d2 = distance("ggx", {"roughness": 0.2}, {"roughness": 0.4}, ["roughness"])
    assert d1 == pytest.approx(d2, rel=1e-12)
    # roughness bounds [0.01, 1]: ln 2 / (ln 1 - ln 0.01)
    assert d1 == pytest.approx(math.log(2) / math.log(100), rel=1e-12)


def test_colour_distance_is_oklab_lightness_for_greys_and_parameters_add_in_quadrature():
    black, white = {"diffuse": (0, 0, 0)}, {"diffuse": (1, 1, 1)}
    assert distance("ggx", black, white, ["diffuse"]) == pytest.approx(1.0, abs=1e-9)
    # two parameters: root sum of squares of each
    p = {"diffuse": (0, 0, 0), "roughness": 0.1}
    q = {"diffuse": (1, 1, 1), "roughness": 0.2}
    both = distance("ggx", p, q, ["diffuse", "roughness"])
    assert both == pytest.approx(math.hypot(1.0, math.log(2) / math.log(100)), rel=1e-9)
    # every parameter compared by default; identical parameters are at distance 0
    assert distance("ggx", p, p) == 0.0
    with pytest.raises(UnknownParameterError, match="roughness"):
        distance("ggx", p, q, ["shininess"])


def test_lerp_is_geometric_in_log_space_and_exact_at_the_ends():
    p1 = {"diffuse": (0.2, 0.1, 0.05), "specular": (0.04, 0.04, 0.04), "roughness": 0.1}
    p2 = {"diffuse": (0.05, 0.1, 0.3), "specular": (0.9, 0.6, 0.2), "roughness": 0.4}
    mid = lerp_params("ggx", p1, p2, 0.5)
    assert mid["roughness"] == pytest.approx(0.2, rel=1e-12)
    assert lerp_params("ggx", p1, p2, 0.0) == lerp_params("ggx", p1, p1, 0.7)
    assert lerp_params("ggx", p1, p2, 1.0)["specular"] == (0.9, 0.6, 0.2)
    per = lerp_params("ggx", p1, p2, {"*": 0.0, "roughness": 1.0})
    assert per["roughness"] == 0.4 and per["diffuse"] == (0.2, 0.1, 0.05)
    # mid colour: Oklab mid-point, so its lightness is the mean of the two lightnesses
    from brdf_usd.colour import rgb_to_lch

    L = rgb_to_lch(np.array([p1["diffuse"], mid["diffuse"], p2["diffuse"]]))[:, 0]
    assert L[1] == pytest.approx(0.5 * (L[0] + L[2]), abs=1e-9)


@pytest.mark.parametrize("t", [-0.1, 1.5, float("nan"), {"roughness": 2.0}])
def test_t_outside_unit_interval_is_refused(t):
    with pytest.raises(ParameterValueError, match=r"\[0, 1\]"):
        lerp_params("ggx", {}, {"roughness": 0.5}, t)


def test_unknown_parameter_in_t_lists_the_valid_ones():
    with pytest.raises(UnknownParameterError, match="'diffuse', 'specular' or 'roughness'"):
        lerp_params("ggx", {}, {}, {"shine": 0.5})


# -- method 5 -------------------------------------------------------------------------------


def _peak(m):
    """Red and blue at the specular peak, normal incidence (nearest bin)."""
    up = np.array([[0.0, 0.0, 1.0]])
    return m.evaluate(up, up, interpolation="nearest")[0]


def test_interpolation_endpoints_are_bit_exact_and_midpoint_lies_between(tables):
    _, m1, f1 = tables["gold"]
    _, m2, f2 = tables["blue_satin"]
    assert interpolate(m1, f1, m2, f2, 0.0).to_bytes() == m1.to_bytes()
    assert interpolate(m1, f1, m2, f2, 1.0).to_bytes() == m2.to_bytes()
    mid = interpolate(m1, f1, m2, f2, 0.5)
    p1, p2, pm = _peak(m1), _peak(m2), _peak(mid)
    lo, hi = np.minimum(p1, p2), np.maximum(p1, p2)
    assert np.all(pm > lo) and np.all(pm < hi)
    _, w1, w2 = interpolation_weights("ggx", f1.params, f2.params, 0.5)
    assert 0 < w1 < 1 and w1 + w2 == pytest.approx(1.0)


def test_per_parameter_t_changes_only_that_parameter(tables):
    _, m1, f1 = tables["gold"]
    _, m2, f2 = tables["blue_satin"]
    t = {"*": 0.0, "roughness": 1.0}
    p_i, w1, _ = interpolation_weights("ggx", f1.params, f2.params, t)
    assert p_i["roughness"] == f2.params["roughness"]
    assert p_i["specular"] == f1.params["specular"]
    assert 0 < w1 < 1
    rough = interpolate(m1, f1, m2, f2, {"*": 0.0, "roughness": 1.0})
    # gold with blue satin's roughness: a lower peak than gold's
    assert _peak(rough)[0] < _peak(m1)[0]


def test_interpolation_of_merl_and_rgl_goes_through_the_merl_grid(tables):
    from brdf_usd.measured.convert import to_merl
    from brdf_usd.measured.rgl import RglBrdf
    from tests.measured.test_rgl import synthetic_fields, tensor_bytes

    _, m1, f1 = tables["gold"]
    rgl = RglBrdf(tensor_bytes(synthetic_fields()))
    f2 = fit(rgl, "ggx")
    as_merl = to_merl(rgl)
    assert interpolate(m1, f1, rgl, f2, 0.0) is m1
    end = interpolate(m1, f1, rgl, f2, 1.0)
    assert end.format == "merl"
    np.testing.assert_array_equal(end.coefficients, as_merl.coefficients)
    mid = interpolate(m1, f1, rgl, f2, 0.5)
    assert mid.format == "merl" and mid.coefficients.shape == m1.coefficients.shape


def test_interpolation_refuses_mismatched_models(tables):
    _, m1, f1 = tables["gold"]
    other = fit(m1, "ashikhmin_shirley")
    with pytest.raises(ParameterValueError, match="same model"):
        interpolate(m1, f1, m1, other, 0.5)


# -- CLI ------------------------------------------------------------------------------------


def _cli(args):
    """Run through brdf_usd.cli.main when the commands are registered, else the click objects."""
    from brdf_usd.cli import COMMANDS

    if args[0] in COMMANDS:
        import io
        from contextlib import redirect_stderr, redirect_stdout

        from brdf_usd.cli import main

        out, err = io.StringIO(), io.StringIO()
        with redirect_stdout(out), redirect_stderr(err):
            code = main(args)
        return code, out.getvalue(), err.getvalue()
    from importlib import import_module

    command = import_module(f"brdf_usd.cli.{args[0]}").command
    result = CliRunner().invoke(command, args[1:], standalone_mode=False, catch_exceptions=True)
    if isinstance(result.exception, BrdfUsdError):
        return 2, result.stdout, f"usdbrdf: error: {result.exception}\n"
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout, ""


def test_cli_help_has_examples():
    for args in (["interpolate", "--help"],):
        code, out, _ = _cli(args)
        assert code == 0 and "Example" in out


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_cli_interpolate_with_fits_and_bad_input(tables, tmp_path):
    (a, _, f1), (b, _, f2) = tables["gold"], tables["blue_satin"]
    fa, fb = tmp_path / "a.json", tmp_path / "b.json"
    fa.write_text(json.dumps(dict(f1.to_dict(), measured_sha256=sha256_file(a))))
    fb.write_text(json.dumps(dict(f2.to_dict(), measured_sha256=sha256_file(b))))
    out0 = tmp_path / "t0.binary"
    code, out, err = _cli(["interpolate", str(a), str(b), "--t", "0", "--fit-a", str(fa),
                           "--fit-b", str(fb), "-o", str(out0), "--json"])
    assert code == 0, err
    assert out0.read_bytes() == a.read_bytes()
    assert json.loads(out)["weights"] == [1.0, 0.0]
    out1 = tmp_path / "t1.binary"
    code, out, err = _cli(["interpolate", str(a), str(b), "--t", "0", "--t-param",
                           "roughness=1", "--fit-a", str(fa), "--fit-b", str(fb),
                           "-o", str(out1), "--json"])
    assert code == 0, err
    assert json.loads(out)["interpolated"]["roughness"] == f2.params["roughness"]
    bad = tmp_path / "bad.binary"
    code, _, err = _cli(["interpolate", str(a), str(b), "--t", "1.5", "--fit-a", str(fa),
                         "--fit-b", str(fb), "-o", str(bad)])
    assert code == 2 and "[0, 1]" in err and not bad.exists()
    code, _, err = _cli(["interpolate", str(a), str(b), "--fit-a", str(fb), "--fit-b", str(fb),
                         "-o", str(bad)])
    assert code == 2 and "sha256" in err and not bad.exists()


def test_main_prints_one_line_and_exits_2_for_bad_input(monkeypatch, capsys, tables, tmp_path):
    from brdf_usd import cli

    monkeypatch.setitem(cli.COMMANDS, "interpolate", "Interpolate two materials.")
    a, b = tables["gold"][0], tables["blue_satin"][0]
    out = tmp_path / "x.binary"
    assert cli.main(["interpolate", str(a), str(b), "--t", "-0.5", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usdbrdf: error: t -0.5") and err.count("\n") == 1
    assert not out.exists()
