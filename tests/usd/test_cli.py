"""The stage commands (brdf_usd.cli.stage) in-process and ``usdbrdf`` as a subprocess."""

from __future__ import annotations

import json
import shutil

import pytest

from brdf_usd.cli import stage as C
from brdf_usd.usd import ops

from .assets import GOLD, PLASTIC, ROOT, usdbrdf


def test_fit_command_reuses_cached_fits(asset, capsys):
    assert C.fit_stage_command(str(asset), ["ggx"], "log", False, None, True) == 0
    records = json.loads(capsys.readouterr().out)
    assert [(r["material"], r["reused"]) for r in records] == [(GOLD, True), (PLASTIC, True)]
    assert C.fit_stage_command(str(asset), ["ggx"], "log", False, GOLD, False) == 0
    assert "reused (file unchanged)" in capsys.readouterr().out


def test_edit_inspect_validate_commands(asset, capsys):
    assert C.edit_stage_command(str(asset), GOLD, None, {"roughness": "0.2"},
                                {"specular": "+60"}, {}, {}, "0.25", True) == 0
    edit = json.loads(capsys.readouterr().out)
    assert edit["blend"] == 0.25 and edit["deltas"]["specular"] == [60.0, 0.0, 0.0]
    assert C.inspect_stage_command(str(asset), True) == 0
    info = json.loads(capsys.readouterr().out)
    gold = info["materials"][0]
    assert gold["path"] == GOLD and gold["fits"]["ggx"]["current"]
    assert gold["edit"]["edited"]["roughness"] == pytest.approx(0.2)
    assert gold["published"] is None
    assert info["edits_layer"].endswith("shot.edits.usda")
    assert C.validate_stage_command(str(asset), False) == 0
    assert "stage is valid" in capsys.readouterr().out
    assert C.inspect_stage_command(str(asset), False) == 0
    text = capsys.readouterr().out
    assert "fit ggx" in text and "not published" in text


def test_validate_fails_with_exit_1_on_a_problem(asset, capsys):
    (asset.parent / "asset" / "tables" / "gold.binary").unlink()
    assert C.validate_stage_command(str(asset), True) == 1
    result = json.loads(capsys.readouterr().out)
    assert not result["ok"] and "gold.binary" in result["materials"][GOLD][0]


def test_cli_errors_are_one_line_exit_2(asset):
    r = usdbrdf("edit", str(asset), "--material", "/World/Looks/silver", "--set",
                "roughness=0.2", cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "/World/Looks/silver" in r.stderr and GOLD in r.stderr and PLASTIC in r.stderr
    r = usdbrdf("publish", str(asset.parent / "missing.usda"), cwd=ROOT)
    assert r.returncode == 2 and "missing.usda" in r.stderr and "does not exist" in r.stderr


def test_demo_on_an_existing_asset_edits_and_publishes(asset):
    # `usdbrdf demo DIR` builds and fits when DIR is new; here the fitted asset is given, so the
    # run checks the rest of the job (cached fits, the hue edit, publish) quickly.
    folder = asset.parent
    r = usdbrdf("demo", str(folder), "--json", "--no-previews", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert [f["reused"] for f in result["fits"]] == [True, True]
    assert result["edit"]["material"] == GOLD
    assert result["edit"]["deltas"]["specular"][0] in (120.0, 60.0, 30.0)
    pub = result["publish"]
    # two edited tables, two sidecars, the version's layer and manifest, and the measured
    # shader's definition (usdbrdf_measured.usda: a version folder resolves on its own)
    assert pub["ok"] and len(pub["written"]) == 7 and pub["version"] == "v001"
    assert sorted(pub["written"]) == sorted(str(p) for p in (folder / "published" / "v001")
                                            .iterdir())
    assert validity(asset)


def validity(stage) -> bool:
    return ops.validate_stage(stage)["ok"]


def test_demo_folder_layout(tmp_path, tables):
    # The layout the demo builds, from given measured files (what --data does), without fitting.
    from brdf_usd.cli.demo import demo_tables

    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(tables["gold"], data / "gold-metallic.binary")
    (data / "notes.txt").write_text("not a table")
    found = demo_tables(tmp_path / "demo", data)
    assert list(found) == ["gold_metallic"]


@pytest.mark.realdata
def test_demo_with_real_rgl_data_publishes_in_the_source_format(rgl_dir, tmp_path):
    from brdf_usd.cli.demo import run_demo
    from brdf_usd.files import sha256_file
    from brdf_usd.measured import load

    data = tmp_path / "data"
    data.mkdir()
    src = data / "chm_orange_rgb.bsdf"
    shutil.copy(rgl_dir / "chm_orange_rgb.bsdf", src)
    before = sha256_file(src)
    result = run_demo(tmp_path / "demo", data, previews=False)
    (m,) = result["publish"]["materials"]
    assert m["edited"] and m["file"].endswith(".bsdf")
    published = load(m["file"])
    assert published.format == "rgl"
    assert sha256_file(m["file"]) != before  # edited
    assert sha256_file(src) == before and sha256_file(
        tmp_path / "demo" / "asset" / "tables" / "chm_orange_rgb.bsdf") == before
    assert result["publish"]["unresolved"] == []
    # a lobe edit of the RGL material publishes with its samples re-placed for the new lobe:
    # the file brdf_usd.edit makes from the source and the stage's fit, byte for byte
    import numpy as np

    from brdf_usd import edit
    from brdf_usd.usd.publish import publish
    from brdf_usd.usd.stage import open_stage, select_materials

    stage_path = result["stage"]
    record = ops.edit_stage(stage_path, m["material"], sets={"roughness": 0.15})
    report = publish(stage_path, with_previews=False)
    (m2,) = report.materials
    stage = open_stage(stage_path)
    mat = select_materials(stage, m["material"])[0]
    base = ops.current_fit(mat, record.model, mat.sha256())
    fit = {"model": base.model, "params": base.params, "errors": {"log": ops.log_error(base)}}
    expected = edit(load(mat.require_file()), fit, record.edited_params, blend=record.blend,
                    transfer=record.transfer)
    published = load(m2["file"])
    assert published.to_bytes() == expected.to_bytes()
    assert not np.array_equal(published.ndf, load(src).ndf)  # placed for the edited lobe


def test_stage_paths_dispatched_by_the_cli(asset, capsys):
    from brdf_usd.cli import main

    assert main(["fit", str(asset), "--model", "ggx", "--json"]) == 0
    assert all(r["reused"] for r in json.loads(capsys.readouterr().out))
    assert main(["edit", str(asset), "--material", GOLD, "--hue", "specular=+30",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["deltas"]["specular"][0] == 30.0
    assert main(["inspect", str(asset), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["materials"][0]["edit"]["model"] == "ggx"
    assert main(["validate", str(asset)]) == 0
    assert main(["publish", str(asset), "--no-previews"]) == 0
    summary = capsys.readouterr().out
    assert "written in v001, without previews (" in summary, summary  # says what it made
    assert "previews included" not in summary
    assert main(["edit", str(asset), "--material", "/Nope", "--set", "roughness=0.2"]) == 2
    assert "/Nope" in capsys.readouterr().err


def test_file_and_stage_edits_resolve_the_same_flags_alike(asset, capsys):
    """One request path: ``usdbrdf edit FILE`` and ``usdbrdf edit STAGE`` turn the same flags
    (an absolute colour with a hue offset of the same colour, a scalar) into the same edit."""
    from brdf_usd.cli.common import parse_request
    from brdf_usd.cli.edit import edited_parameters
    from brdf_usd.models import MODELS
    from brdf_usd.usd.stage import get_material, open_stage

    flags = ({"roughness": "0.2", "specular": "0.9,0.6,0.2"}, {"specular": "+60"}, {},
             {"specular": "-0.05"})
    assert C.edit_stage_command(str(asset), GOLD, "ggx", *flags, None, True) == 0
    stage_edit = json.loads(capsys.readouterr().out)["edited"]
    stage = open_stage(str(asset))  # held: its prims expire with it
    mat = get_material(stage, GOLD)
    fit = ops.current_fit(mat, "ggx", mat.sha256())
    file_edit = edited_parameters(MODELS["ggx"], fit.params, parse_request(*flags))
    assert file_edit.keys() == stage_edit.keys()
    for name, value in file_edit.items():
        assert value == pytest.approx(stage_edit[name], rel=1e-12), name
    assert file_edit["specular"] != pytest.approx((0.9, 0.6, 0.2))  # the hue offset applies
