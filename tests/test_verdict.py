"""One plausibility verdict: `usdbrdf edit` (printed), the editor (live), `usdbrdf validate`
(files and stages) and the publish gate judge the same edits the same way, on the edited table
itself, for MERL and RGL measurements."""

from __future__ import annotations

import json
import shutil

import pytest

from brdf_usd.cli import main
from brdf_usd.errors import ValidationError
from brdf_usd.usd import author as A
from brdf_usd.usd import ops
from brdf_usd.usd.build import build_demo_asset
from brdf_usd.usd.publish import publish
from brdf_usd.usd.stage import get_material, open_stage

from .conftest import DATA
from .editor.conftest import Client

#: (name, edit as `usdbrdf edit --set` values): plausible, implausible and borderline edits.
EDITS = {
    "plausible": {"roughness": "0.3"},
    "white diffuse": {"diffuse": "0.9,0.9,0.9"},  # far beyond 1 at grazing
    # around the tolerance at grazing (albedo 1.0099 and 1.024 against 1.01)
    "borderline": {"diffuse": "0.59,0.05,0.05"},
    "just over": {"diffuse": "0.6,0.05,0.05"},
}


def _asset(tmp_path, table, name):
    stage = build_demo_asset(tmp_path / "asset", {name: table})
    ops.fit_stage(stage, ["ggx"], "log")
    return stage, f"/World/Looks/{name}"


def _four_verdicts(tmp_path, stage, prim, sets, capsys):
    """(usdbrdf edit FILE, editor preview, validate FILE and STAGE, publish gate) verdicts."""
    work = tmp_path / "work"
    if work.exists():
        shutil.rmtree(work)
    shutil.copytree(stage.parent, work)
    stage = work / stage.name
    held = open_stage(stage)  # the prims live with it
    mat = get_material(held, prim)
    src = mat.require_file()
    base = A.read_fit(mat.prim, "ggx")
    fit_json = work / "fit.json"
    fit_json.write_text(json.dumps(base.to_fit().to_dict()))
    # 1. usdbrdf edit FILE --fit (the stage's fit) -o OUT --json
    out = work / f"edited{src.suffix}"
    args = ["edit", str(src), "--fit", str(fit_json), "-o", str(out), "--json"]
    for k, v in sets.items():
        args += ["--set", f"{k}={v}"]
    capsys.readouterr()
    code = main(args)  # exit 1 when the table it wrote is not plausible, as validate
    cli = json.loads(capsys.readouterr().out)["plausibility"]["ok"]
    assert code == (0 if cli else 1)
    # 3a. usdbrdf validate OUT (the edited file on its own)
    capsys.readouterr()
    file_ok = main(["validate", str(out), "--json"]) == 0
    capsys.readouterr()
    # the same edit stored on the stage
    assert main(["edit", str(stage), "--material", prim, "--json",
                 *[a for k, v in sets.items() for a in ("--set", f"{k}={v}")]]) == 0
    stage_edit = json.loads(capsys.readouterr().out)["plausibility"]["ok"]
    # 2. the editor's live verdict
    from brdf_usd.editor import EditorServer

    with EditorServer(str(stage), size=32) as server:
        c = Client(server.url)
        status, r = c.post("/api/preview", {"prim": prim, "size": 32})
        assert status == 200, r
    editor = r["plausibility"]["ok"]
    # 3b. usdbrdf validate STAGE
    stage_ok = ops.validate_stage(stage)["ok"]
    # 4. the publish gate
    try:
        publish(stage, with_previews=False)
        gate = True
    except ValidationError as exc:
        assert "the edited measurement" in str(exc)
        gate = False
    return {"edit FILE": cli, "edit STAGE": stage_edit, "editor": editor,
            "validate FILE": file_ok, "validate STAGE": stage_ok, "publish": gate}


@pytest.mark.parametrize("edit", list(EDITS))
@pytest.mark.slow
def test_one_verdict_on_merl(tmp_path, edit, capsys):
    from brdf_usd.measured.synthetic import synthetic_merl

    table, _ = synthetic_merl(seed=1, preset="red_plastic")
    src = table.save(tmp_path / "red_plastic.binary")
    stage, prim = _asset(tmp_path, src, "red_plastic")
    got = _four_verdicts(tmp_path, stage, prim, EDITS[edit], capsys)
    assert len(set(got.values())) == 1, got
    want = {"plausible": True, "white diffuse": False, "just over": False}.get(edit)
    if want is not None:
        assert got["publish"] is want, got


@pytest.mark.parametrize("edit, want", [
    # a little glossier (the fit: 0.086), its energy kept slice by slice (A_T = A_c A_e / A_f)
    ({"roughness": "0.07"}, True),
    # rougher: the fit is plausible now (F0 and diffuse bounded together), and so is the edit
    ({"roughness": "0.1"}, True),
    ({"diffuse": "0.3,0.2,0.1"}, False),  # adds 0.27 to a red albedo of 0.97
])
def test_one_verdict_on_rgl(tmp_path, edit, want, capsys):
    rgl = DATA / "rgl" / "chm_orange_rgb.bsdf"
    if not rgl.is_file():
        pytest.skip(f"real data not available: {rgl} is absent")
    stage, prim = _asset(tmp_path, rgl, "chm_orange")
    got = _four_verdicts(tmp_path, stage, prim, edit, capsys)
    assert len(set(got.values())) == 1, got
    assert got["publish"] is want, got
