"""The editor's verdict is the verdict of the table publish writes: the editor session driven
in-process (check, then save), the stage published for real, and the written table read back
and judged on its own (an RGL lobe edit, whose table publish re-places, and a large edit
through a library, whose table publish blends with the library's materials)."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import LIB_SATIN, _author_fit

GOLD = {"diffuse": (0.05, 0.03, 0.02), "specular": (0.95, 0.64, 0.27), "roughness": 0.4,
        "coat": 0.0, "retro": False, "noise": 0.0, "holes": 0.0}
PRIM = "/World/Looks/gold"


def _check_then_save(stage, prim, change: dict, library=None) -> dict:
    """The editor's check of the stored state with ``change`` applied, then Save."""
    from brdf_usd.editor.session import EditorSession

    session = EditorSession(str(stage), size=32, library=library)
    try:
        stored = session.material(prim)["stored"]
        state = {**stored, **change, "set": {**stored["set"], **change.get("set", {})}}
        check = session.check(state)
        session.save(state)
    finally:
        session.close()
    return check


def _published(stage, prim):
    """(the published table of ``prim``, its measured source) after a real publish."""
    from brdf_usd.measured import load
    from brdf_usd.usd.publish import publish
    from brdf_usd.usd.stage import get_material, open_stage

    report = publish(stage, with_previews=False)
    item = next(m for m in report.materials if m["material"] == prim)
    source = get_material(open_stage(stage), prim).require_file()
    return load(item["file"]), load(source)


def _same_verdict(check: dict, table, source) -> None:
    from brdf_usd.editor.previews import SLICE_THETA_O, incident_plane
    from brdf_usd.physics import verdict

    report = verdict(table, source)
    mine = check["plausibility"]["edited"]
    assert mine["ok"] == report.ok
    assert mine["max_albedo"] == pytest.approx(report.max_albedo, rel=1e-6)
    # the slice the editor draws is the published table's own
    wi, wo = incident_plane(check["slice"]["theta_i"], SLICE_THETA_O)
    np.testing.assert_allclose(check["slice"]["edited"], table.evaluate(wi, wo), rtol=1e-6,
                               atol=1e-9)


@pytest.mark.slow
def test_rgl_lobe_edit_editor_judges_the_replaced_table_publish_writes(tmp_path):
    from brdf_usd.edit import edit
    from brdf_usd.measured.rgl.writer import resample
    from brdf_usd.measured.synthetic import synthetic_merl
    from brdf_usd.physics import verdict
    from brdf_usd.usd.build import build_demo_asset
    from brdf_usd.usd.stage import open_stage

    # an RGL file on the database's grid (8 incident elevations, 32 x 32 samples)
    gold = synthetic_merl(**GOLD)[0]
    rgl = resample(gold, theta_i=np.radians(np.linspace(0.0, 90.0, 8)), resolution=32)
    path = rgl.save(tmp_path / "gold.bsdf")
    stage = build_demo_asset(tmp_path / "asset", {"gold": path})
    fit = {k: GOLD[k] for k in ("diffuse", "specular", "roughness")}
    _author_fit(open_stage(stage), PRIM, "ggx", fit)
    check = _check_then_save(stage, PRIM, {"set": {"roughness": 0.24}})
    table, source = _published(stage, PRIM)
    assert table.shape[0] > source.shape[0]  # publish re-placed the samples
    _same_verdict(check, table, source)
    # the source's own grid, which the editor judged before, gives another verdict
    kept = edit(source, {"model": "ggx", "params": fit, "errors": {"log": 0.01}},
                {"roughness": 0.24}, placement="keep")
    assert verdict(kept, source).max_albedo != pytest.approx(
        check["plausibility"]["edited"]["max_albedo"], rel=1e-3)


@pytest.mark.slow
def test_library_edit_editor_judges_the_blend_publish_writes(library_copy):
    stage, library = library_copy
    check = _check_then_save(stage, LIB_SATIN, {"library": True, "set": {"roughness": 0.12}},
                             library=str(library))
    assert [m["name"] for m in check["applies_to"]["materials"]] == ["glossy"]
    table, source = _published(stage, LIB_SATIN)
    _same_verdict(check, table, source)
