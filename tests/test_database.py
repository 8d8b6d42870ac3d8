"""Material database, nearest neighbours, large edits through the database, interpolation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from brdf_usd.database import (
    Database,
    DatabaseError,
    distance,
    edit_nearest,
    interpolate,
    interpolation_weights,
    lerp_params,
)
from brdf_usd.edit import edit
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


@pytest.fixture(scope="module")
def db(tables, tmp_path_factory):
    folder = tmp_path_factory.mktemp("lib") / "lib"
    database = Database.open(folder, create=True)
    for path, _, _ in tables.values():
        database.add(path)
    return database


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


# -- database -------------------------------------------------------------------------------


def test_database_round_trip_through_the_index(db, tables):
    again = Database.open(db.folder)
    assert again.names == sorted(PRESETS)
    for name, (path, _, _) in tables.items():
        rec = again.entry(name)
        assert rec["sha256"] == sha256_file(path)
        assert rec["format"] == "merl"
        assert (again.folder / rec["file"]).read_bytes() == path.read_bytes()
        f = again.fit(name, "ggx")
        assert f.to_dict() == db.fit(name, "ggx").to_dict()
        assert f.measured_sha256 == rec["sha256"]
    index = json.loads((db.folder / "index.json").read_text())
    assert index["version"] == 1 and set(index["materials"]) == set(PRESETS)


def test_fit_is_reused_while_the_sha_matches_and_redone_when_it_changes(tables, tmp_path):
    path, m, _ = tables["gold"]
    database = Database.open(tmp_path / "lib", create=True)
    database.add(path, name="g")
    first = database.entry("g")["fits"]["ggx"]
    database.add(path, name="g")  # same content: the stored fit (same seconds) is kept
    assert Database.open(tmp_path / "lib").entry("g")["fits"]["ggx"] == first
    # other content under the same name: refitted against the new hash
    other = m.replace(m.coefficients * 0.5).save(tmp_path / "gold_dark.binary")
    database.add(other, name="g")
    rec = Database.open(tmp_path / "lib").entry("g")
    assert rec["sha256"] == sha256_file(other) != first["measured_sha256"]
    assert rec["fits"]["ggx"]["measured_sha256"] == rec["sha256"]
    database.remove("g")
    assert Database.open(tmp_path / "lib").names == []
    assert not (tmp_path / "lib" / "materials" / "g.binary").exists()


def test_unknown_material_and_missing_database_name_the_choices(db, tmp_path):
    with pytest.raises(DatabaseError, match="'blue_satin', 'gold' or 'red_plastic'"):
        db.fit("copper", "ggx")
    with pytest.raises(DatabaseError, match=r"no index\.json"):
        Database.open(tmp_path / "nothing")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "index.json").write_text("{not json")
    with pytest.raises(DatabaseError, match=r"index\.json"):
        Database.open(tmp_path / "bad")


def test_nearest_picks_the_material_with_the_nearest_fit(db, tables):
    gold = tables["gold"][2].params
    near = db.nearest("ggx", gold, k=2)
    assert near[0] == ("gold", 0.0)
    assert near[1][1] > 0
    # by roughness alone: blue satin (true roughness 0.55) is the roughest of the three
    assert tables["blue_satin"][2].params["roughness"] > 0.45
    # an edit of blue satin: the parameters not given are its fit's, so only roughness differs
    satin = tables["blue_satin"][2].params
    near = db.nearest("ggx", {"roughness": 0.9}, k=3, base=satin)
    assert near[0][0] == "blue_satin"
    fitted = satin["roughness"]
    assert near[0][1] == pytest.approx(math.log(0.9 / fitted) / math.log(100), rel=1e-9)
    assert near[0][1] < near[1][1] <= near[2][1]
    # otherwise every parameter is compared, those not given at the library's median
    from brdf_usd.models.space import distance, median_params

    fits = {n: tables[n][2].params for n in ("gold", "red_plastic", "blue_satin")}
    query = {**median_params("ggx", fits.values()), "roughness": 0.9}
    want = sorted((distance("ggx", query, p), n) for n, p in fits.items())
    got = db.nearest("ggx", {"roughness": 0.9}, k=3)
    assert [n for n, _ in got] == [n for _, n in want]
    assert [d for _, d in got] == pytest.approx([d for d, _ in want], rel=1e-9)
    with pytest.raises(UnknownParameterError, match="valid parameters"):
        db.nearest("ggx", {"shine": 1.0})


# -- method 4b ------------------------------------------------------------------------------


def test_edit_nearest_k1_equals_edit_on_the_nearest_material(db, tables):
    target = dict(tables["blue_satin"][2].params, roughness=0.45)
    name = db.nearest("ggx", target, k=1)[0][0]
    assert name == "blue_satin"
    got = edit_nearest(db, "ggx", target, k=1)
    _, m, _ = tables[name]
    want = edit(m, db.fit(name, "ggx"), target)
    assert got.to_bytes() == want.to_bytes()


def test_edit_nearest_k2_lies_between_the_two_edits(db, tables):
    target = {"roughness": 0.4}
    (a, da), (b, db_) = db.nearest("ggx", target, k=2)
    ea = edit(db.load(a), db.fit(a, "ggx"), target).samples
    eb = edit(db.load(b), db.fit(b, "ggx"), target).samples
    got = edit_nearest(db, "ggx", target, k=2).samples
    both = np.isfinite(ea) & np.isfinite(eb)
    wa = (1 / da) / (1 / da + 1 / db_)
    assert np.allclose(got[both], wa * ea[both] + (1 - wa) * eb[both], rtol=1e-12, atol=1e-12)
    with pytest.raises(ParameterValueError, match="1 or 2"):
        edit_nearest(db, "ggx", target, k=3)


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
    for args in (["interpolate", "--help"], ["db", "--help"], ["db", "edit", "--help"]):
        code, out, _ = _cli(args)
        assert code == 0 and "Example" in out


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_cli_db_add_list_nearest_edit(tables, tmp_path):
    lib = tmp_path / "lib"
    gold, satin = tables["gold"][0], tables["blue_satin"][0]
    code, out, err = _cli(["db", "add", str(lib), str(gold), str(satin), "--json"])
    assert code == 0, err
    assert json.loads(out)["added"] == ["gold", "blue_satin"]
    code, out, _ = _cli(["db", "list", str(lib), "--json"])
    mats = json.loads(out)["materials"]
    assert sorted(mats) == ["blue_satin", "gold"] and "ggx" in mats["gold"]["fits"]
    code, out, _ = _cli(["db", "nearest", str(lib), "--model", "ggx", "--set", "roughness=0.6",
                         "--k", "2", "--json"])
    near = json.loads(out)["nearest"]
    assert [n["name"] for n in near] == ["blue_satin", "gold"]
    dest = tmp_path / "edited.binary"
    code, out, err = _cli(["db", "edit", str(lib), "--set", "roughness=0.5", "-o", str(dest),
                           "--json"])
    assert code == 0, err
    database = Database.open(lib)
    want = edit(database.load("blue_satin"), database.fit("blue_satin", "ggx"),
                {"roughness": 0.5})
    assert dest.read_bytes() == bytes(want.to_bytes())
    # bad input: one line, exit 2, nothing written
    bad = tmp_path / "bad.binary"
    code, _, err = _cli(["db", "edit", str(lib), "--set", "shine=1", "-o", str(bad)])
    assert code == 2 and "valid parameters" in err and err.count("\n") == 1
    assert not bad.exists()
    stored = lib / database.entry("gold")["file"]
    before = stored.read_bytes()
    code, _, err = _cli(["db", "edit", str(lib), "--set", "roughness=0.3", "-o", str(stored)])
    assert code == 2 and "is a file of the database" in err
    assert stored.read_bytes() == before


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

    monkeypatch.setitem(cli.COMMANDS, "db", "Material database.")
    monkeypatch.setitem(cli.COMMANDS, "interpolate", "Interpolate two materials.")
    a, b = tables["gold"][0], tables["blue_satin"][0]
    out = tmp_path / "x.binary"
    assert cli.main(["interpolate", str(a), str(b), "--t", "-0.5", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usdbrdf: error: t -0.5") and err.count("\n") == 1
    assert cli.main(["db", "list", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "not a material database" in err and err.count("\n") == 1
    assert not out.exists()
