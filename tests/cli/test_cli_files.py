"""The CLI on measured files: fit, edit, inspect, validate; bad input -> one line, exit 2."""

from __future__ import annotations

import json
import struct
import subprocess
import sys

import numpy as np
import pytest

import brdf_usd
from brdf_usd.cli import COMMANDS, main
from brdf_usd.files import sha256_file
from brdf_usd.measured.synthetic import synthetic_merl

TRUTH = {"diffuse": (0.05, 0.03, 0.01), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}


@pytest.fixture(scope="module")
def merl(tmp_path_factory):
    table, _ = synthetic_merl(seed=1, **TRUTH)
    return table.save(tmp_path_factory.mktemp("cli") / "gold.binary")


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(code, err):
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("usdbrdf: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_has_help_with_an_example(capsys, name):
    code, out, _ = run(capsys, name, "--help")
    assert code == 0
    assert "Example" in out


def test_fit_json_has_the_contract_keys(capsys, merl):
    code, out, _ = run(capsys, "fit", merl, "--model", "ggx", "--metric", "log", "--json")
    assert code == 0
    data = json.loads(out)
    assert {"model", "metric", "params", "errors", "seconds"} <= set(data)
    assert data["model"] == "ggx" and data["metric"] == "log"
    assert set(data["errors"]) == {"log", "l2"}
    assert data["params"]["roughness"] == pytest.approx(0.3, rel=0.15)


def test_edit_writes_a_new_file_and_leaves_the_source(capsys, merl, tmp_path):
    before = sha256_file(merl)
    out_path = tmp_path / "edited.binary"
    code, out, err = run(
        capsys, "edit", merl, "--model", "ggx", "--set", "roughness=0.2",
        "--set", "specular=0.9,0.6,0.2", "--hue", "specular=+120", "--blend", "auto",
        "-o", out_path, "--json",
    )
    assert code == 0, err
    report = json.loads(out)
    assert report["edited"]["roughness"] == pytest.approx(0.2)
    assert 0.0 <= report["blend"] <= 1.0
    assert sha256_file(merl) == before
    edited = brdf_usd.load(out_path)
    source = brdf_usd.load(merl)
    # unmeasured bins stay unmeasured, measured ones changed
    assert np.array_equal(edited.valid, source.valid)
    assert not np.array_equal(edited.coefficients, source.coefficients)
    # the hue of the specular lobe moved: at the mirror peak the blue/red balance changed
    wi = np.array([0.0, np.sin(0.3), np.cos(0.3)])
    wo = np.array([0.0, -np.sin(0.3), np.cos(0.3)])
    r0, r1 = source.evaluate(wi, wo), edited.evaluate(wi, wo)
    assert r1[2] / r1[0] > 2 * (r0[2] / r0[0])


def test_edit_with_a_saved_fit_and_no_change_is_bit_identical(capsys, merl, tmp_path):
    fit_path = tmp_path / "fit.json"
    code, _, err = run(capsys, "fit", merl, "-o", fit_path)
    assert code == 0, err
    out_path = tmp_path / "same.binary"
    code, _, err = run(capsys, "edit", merl, "--fit", fit_path, "-o", out_path)
    assert code == 0, err
    assert out_path.read_bytes() == merl.read_bytes()


def test_inspect_and_validate(capsys, merl, tmp_path):
    code, out, _ = run(capsys, "inspect", merl, "--json")
    assert code == 0
    info = json.loads(out)
    assert info["format"] == "merl" and info["sha256"] == sha256_file(merl)
    code, out, _ = run(capsys, "validate", merl, "--json")
    assert code == 0 and json.loads(out)["ok"] is True
    # ten times brighter cannot conserve energy: validate says so with exit code 1
    bright = brdf_usd.load(merl)
    bright = bright.replace(bright.coefficients * 10.0).save(tmp_path / "bright.binary")
    code, out, _ = run(capsys, "validate", bright)
    assert code == 1 and "NOT plausible" in out


def _bad_files(tmp, merl):
    head = struct.pack("<3i", 90, 90, 180)
    files = {
        "truncated": (tmp / "t.binary", merl.read_bytes()[:5000]),
        "header": (tmp / "h.binary", struct.pack("<3i", 90, 90, 91) + b"\0" * 64),
        "gigabytes": (tmp / "g.binary", struct.pack("<3i", 1 << 30, 1 << 30, 1 << 30)),
        "nan": (tmp / "n.binary", head + np.full(3 * 1458000, np.nan).tobytes()),
        "not merl": (tmp / "x.binary", b"PNG\x89 not a brdf at all" * 10),
        "not rgl": (tmp / "x.bsdf", b"not a tensor file" * 10),
    }
    for path, data in files.values():
        path.write_bytes(data)
    return {k: v[0] for k, v in files.items()}


@pytest.mark.parametrize("case", ["truncated", "header", "gigabytes", "nan", "not merl", "not rgl"])
def test_bad_files_get_one_line_and_exit_2(capsys, tmp_path, merl, case):
    path = _bad_files(tmp_path, merl)[case]
    before = path.read_bytes()
    out_path = tmp_path / "out.binary"
    for args in (["fit", path], ["inspect", path], ["edit", path, "-o", out_path]):
        code, _, err = run(capsys, *args)
        line = one_error_line(code, err)
        assert str(path) in line
        assert not out_path.exists()
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    "args, words",
    [
        (["--model", "phong"], ["'ggx'", "'abc'", "'ashikhmin_shirley'"]),
        (["--set", "shininess=3"], ["shininess", "'roughness'", "'specular'"]),
        (["--set", "roughness=7"], ["roughness", "bounds"]),
        (["--set", "roughness=abc"], ["roughness"]),
        (["--set", "specular=nan,1,1"], ["specular", "finite"]),
        (["--hue", "roughness=+10"], ["roughness", "colour"]),
        (["--blend", "2"], ["--blend"]),
    ],
)
def test_bad_edit_arguments_name_what_is_wrong(capsys, tmp_path, merl, args, words):
    out_path = tmp_path / "out.binary"
    code, _, err = run(capsys, "edit", merl, *args, "-o", out_path)
    line = one_error_line(code, err)
    for w in words:
        assert w in line
    assert not out_path.exists()


def test_unwritable_outputs(capsys, tmp_path, merl):
    for target in (tmp_path / "missing" / "out.binary", tmp_path, merl):
        code, _, err = run(capsys, "edit", merl, "--set", "roughness=0.2", "-o", target)
        one_error_line(code, err)
    assert not list(tmp_path.glob(".*.tmp"))


def test_subprocess_entry_point(tmp_path, merl):
    exe = [sys.executable, "-c", "from brdf_usd.cli import run; run()"]
    ok = subprocess.run([*exe, "inspect", str(merl)], capture_output=True, text=True)
    assert ok.returncode == 0 and "merl measured BRDF" in ok.stdout
    bad = subprocess.run([*exe, "fit", str(tmp_path / "nope.binary")], capture_output=True,
                         text=True)
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "nope.binary" in bad.stderr


def test_hue_offsets_respect_the_parameter_bounds_not_unit_colours():
    from brdf_usd.cli.edit import edited_parameters
    from brdf_usd.colour import rgb_to_lch
    from brdf_usd.models import MODELS

    abc = MODELS["abc"]
    fitted = abc.check({"diffuse": (0.01, 0.006, 0.0004), "A": (1.69, 1.15, 0.42), "B": 53.7,
                        "C": 1.51, "ior": 9.03})
    edited = edited_parameters(abc, fitted, {"set": {}, "hue": {"A": 30.0}})
    # A is a lobe scale above 1: the hue turns, the lightness stays (no clip to white)
    assert max(edited["A"]) > 1.0
    before, after = rgb_to_lch(np.array(fitted["A"])), rgb_to_lch(np.array(edited["A"]))
    assert after[0] == pytest.approx(before[0], abs=1e-6)
    assert (after[2] - before[2]) % 360 == pytest.approx(30, abs=1.0)
