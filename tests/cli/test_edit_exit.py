"""``usdbrdf edit FILE -o OUT`` that writes an implausible table: the file is written, one
stderr line says so and what to do next, exit code 1 (as ``usdbrdf validate``)."""

from __future__ import annotations

import json

import pytest

from brdf_usd.cli import main
from brdf_usd.measured.synthetic import synthetic_merl

#: A measurement with a sharp coat the GGX fit misses: it reflects 0.99 (plausible), its fit
#: 0.90; raising the specular by 5% gives a table of about 1.03 under a model of 0.93.
COATED = {"diffuse": (0.15, 0.15, 0.15), "specular": (0.9, 0.9, 0.9), "roughness": 0.3,
          "coat": 1.0, "coat_roughness": 0.05, "noise": 0.0, "holes": 0.0}


@pytest.fixture(scope="module")
def coated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("coated")
    src = synthetic_merl(seed=1, **COATED)[0].save(folder / "coated.binary")
    fit_path = folder / "coated.fit.json"
    assert main(["fit", str(src), "-o", str(fit_path)]) == 0
    return src, fit_path


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.slow
def test_an_implausible_edit_is_written_exits_1_and_says_what_blend_helps(capsys, coated,
                                                                         tmp_path):
    src, fit_path = coated
    fit = json.loads(fit_path.read_text())["params"]
    brighter = ",".join(f"{1.05 * v:.6f}" for v in fit["specular"])
    out = tmp_path / "bright.binary"
    code, stdout, err = run(capsys, "edit", src, "--fit", fit_path, "--set",
                            f"specular={brighter}", "-o", out)
    assert code == 1, err
    assert out.is_file() and "NOT plausible" in stdout
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert str(out) in lines[0] and "NOT plausible" in lines[0] and "--blend" in lines[0]
    # validate agrees about the written file
    assert run(capsys, "validate", out)[0] == 1
    # the blend it names makes the same edit plausible
    blend = lines[0].split("--blend ")[1].split()[0]
    code, _, err = run(capsys, "edit", src, "--fit", fit_path, "--set",
                       f"specular={brighter}", "--blend", blend, "-o", tmp_path / "ok.binary")
    assert code == 0, err
    assert err == ""
    # --json: the report on stdout, the line on stderr, exit 1
    code, stdout, err = run(capsys, "edit", src, "--fit", fit_path, "--set",
                            f"specular={brighter}", "-o", tmp_path / "j.binary", "--json")
    assert code == 1 and json.loads(stdout)["plausibility"]["ok"] is False
    assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_an_edit_whose_model_reflects_too_much_says_no_blend_helps(capsys, coated, tmp_path):
    src, fit_path = coated
    out = tmp_path / "white.binary"
    code, _, err = run(capsys, "edit", src, "--fit", fit_path, "--set",
                       "diffuse=0.6,0.6,0.6", "-o", out)
    assert code == 1 and out.is_file()
    line = err.strip()
    assert "\n" not in line and "no blend helps" in line and "edited model" in line
