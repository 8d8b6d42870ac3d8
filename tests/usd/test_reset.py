"""``usdbrdf edit STAGE --material PRIM --reset [NAME]``: undo an edit, or one delta of it,
in the edits layer; and what an edit the verdict fails says to do next."""

from __future__ import annotations

import shlex

from brdf_usd.usd import author as A
from brdf_usd.usd import ops
from brdf_usd.usd.stage import get_material, open_stage

from .assets import GOLD, ROOT, tree, usdbrdf


def _edit(path):
    stage = open_stage(path)  # held while the prim is read
    return A.read_edit(get_material(stage, GOLD).prim)


def test_reset_one_delta_keeps_the_others(asset):
    ops.edit_stage(asset, GOLD, "ggx", sets={"roughness": 0.2}, hue={"specular": 60.0},
                   blend=0.25)
    own = tree(asset.parent / "asset")
    r = usdbrdf("edit", str(asset), "--material", GOLD, "--reset", "roughness", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "the edit keeps specular" in r.stdout and "is plausible" in r.stdout
    edit = _edit(asset)
    assert set(edit.deltas) == {"specular"} and edit.deltas["specular"][0] == 60.0
    assert edit.blend == 0.25  # the blend and the transfer stay
    stage = open_stage(asset)
    fit = ops.current_fit(get_material(stage, GOLD), "ggx")
    _, _, params = ops.resolve_edit(get_material(stage, GOLD))
    assert params["roughness"] == fit.params["roughness"]  # back to the fit
    assert tree(asset.parent / "asset") == own  # the asset's own layers untouched


def test_reset_removes_the_whole_edit_and_publish_then_uses_the_measurement(asset):
    from brdf_usd.usd.publish import publish

    ops.edit_stage(asset, GOLD, "ggx", sets={"roughness": 0.2})
    r = usdbrdf("edit", str(asset), "--material", GOLD, "--reset", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "edit removed" in r.stdout
    assert _edit(asset) is None
    layer = (asset.parent / "shot.edits.usda").read_text()
    gold = layer[layer.index('over "gold"'):layer.index('over "red_plastic"')]
    assert "brdf:edit" not in gold and "BrdfEditAPI" not in gold  # no `delete` entry left
    report = publish(asset, with_previews=False)
    gold_out = next(m for m in report.materials if m["material"] == GOLD)
    assert not gold_out["edited"]
    # and a new edit after the reset is stored as any other
    ops.edit_stage(asset, GOLD, "ggx", sets={"roughness": 0.25})
    assert set(_edit(asset).deltas) == {"roughness"}


def test_reset_refusals_are_one_line_and_change_nothing(asset):
    ops.edit_stage(asset, GOLD, "ggx", sets={"roughness": 0.2})
    layer = asset.parent / "shot.edits.usda"
    before = layer.read_bytes()
    for args, words in [
        (["--reset", "specular"], ["no such delta", "'roughness'"]),
        (["--reset", "--set", "roughness=0.3"], ["without edit flags"]),
        (["--reset", "roughness", "--library", "lib.usda"], ["without edit flags"]),
    ]:
        r = usdbrdf("edit", str(asset), "--material", GOLD, *args, cwd=ROOT)
        assert r.returncode == 2, (args, r.stderr)
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
        assert all(w in r.stderr for w in words), r.stderr
    assert layer.read_bytes() == before
    ops.reset_edit(asset, GOLD)
    r = usdbrdf("edit", str(asset), "--material", GOLD, "--reset", cwd=ROOT)
    assert r.returncode == 2 and "has no edit to reset" in r.stderr
    table = asset.parent / "asset" / "tables" / "gold.binary"
    r = usdbrdf("edit", str(table), "--reset", cwd=ROOT)
    assert r.returncode == 2 and "--reset" in r.stderr and "stage" in r.stderr


def test_a_failing_edit_says_what_to_do_and_the_command_it_prints_works(asset):
    # gold at roughness 0.05 reflects more than it receives at grazing angles: publish refuses
    r = usdbrdf("edit", str(asset), "--material", GOLD, "--set", "specular=0.95,0.9,0.9",
                "--set", "roughness=0.04", cwd=ROOT)
    assert r.returncode in (0, 1), r.stderr
    assert "NOT plausible" in r.stdout and "publish will refuse this edit" in r.stdout
    assert "run `usdbrdf publish" not in r.stdout
    lines = [ln.split("#")[0].strip() for ln in r.stdout.splitlines()
             if ln.strip().startswith("usdbrdf edit") and "--reset" in ln]
    assert lines and lines[-1].endswith("--reset"), r.stdout
    undo = shlex.split(lines[-1])[1:]
    r2 = usdbrdf(*undo, cwd=ROOT)
    assert r2.returncode == 0, r2.stderr
    assert _edit(asset) is None and ops.material_verdict(asset, GOLD).ok
