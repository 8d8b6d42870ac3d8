"""Fits on stages (cached by hash) and edits as deltas in the edits layer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from brdf_usd.errors import HashMismatchError, ParameterValueError, StageError
from brdf_usd.files import sha256_file
from brdf_usd.usd import author as A
from brdf_usd.usd import ops
from brdf_usd.usd.stage import get_material, open_stage

from .assets import GOLD, GOLD_B, replace_table


def _fit(stage_path, prim=GOLD, model="ggx"):
    stage = open_stage(stage_path)
    return A.read_fit(stage.GetPrimAtPath(prim), model)


def test_fit_recovers_known_parameters_and_records_the_hash(asset, tables):
    from brdf_usd.measured.synthetic import SYNTHETIC_MATERIALS

    f = _fit(asset)
    truth = SYNTHETIC_MATERIALS["gold"]
    assert f.metric == "log" and f.error is not None and f.error > 0
    assert f.params["roughness"] == pytest.approx(truth["roughness"], rel=0.02)
    assert np.allclose(f.params["specular"], truth["specular"], atol=0.02)
    sha = sha256_file(asset.parent / "asset" / "tables" / "gold.binary")
    stage = open_stage(asset)
    prim = stage.GetPrimAtPath(GOLD)
    assert f.sha256 == sha == prim.GetAttribute("brdf:measured:sha256").Get()
    assert set(A.provenance(prim, "fit:ggx")["errors"]) == {"log", "l2"}


def test_fits_are_reused_while_the_file_matches(asset):
    edits = asset.with_name("shot.edits.usda")
    before = edits.read_bytes()
    records = ops.fit_stage(asset, ["ggx"])
    assert [r.reused for r in records] == [True, True]
    assert edits.read_bytes() == before  # nothing re-authored


def test_hash_mismatch_refit_or_clear_error(asset, tables):
    replace_table(asset, "gold", tables["gold_b"])
    with pytest.raises(HashMismatchError) as exc:
        ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    assert GOLD in str(exc.value) and "usdbrdf fit" in str(exc.value)
    problems = ops.validate_stage(asset)["materials"][GOLD]
    assert any("sha256" in p for p in problems)
    records = ops.fit_stage(asset, ["ggx"], material=GOLD)
    assert [r.reused for r in records] == [False]
    assert records[0].fit.params["roughness"] == pytest.approx(GOLD_B["roughness"], rel=0.03)
    assert ops.validate_stage(asset)["ok"]


def test_edit_is_stored_as_deltas_in_the_edits_layer_only(asset):
    looks = asset.parent / "asset" / "looks.usda"
    looks_before = looks.read_bytes()
    root_before = asset.read_text()
    fit = _fit(asset)
    rec = ops.edit_stage(asset, GOLD, sets={"roughness": 0.2}, hue={"specular": 60.0},
                         blend="auto")
    # deltas in each parameter's edit space: log ratio for roughness, hue offset for colours
    assert rec.deltas["roughness"] == pytest.approx(math.log(0.2 / fit.params["roughness"]))
    assert rec.deltas["specular"] == (60.0, 0.0, 0.0)
    assert rec.edited_params["roughness"] == pytest.approx(0.2)
    stage = open_stage(asset)
    prim = stage.GetPrimAtPath(GOLD)
    edit = A.read_edit(prim)
    assert edit.deltas["roughness"] == pytest.approx(rec.deltas["roughness"], abs=1e-12)
    assert edit.blend_value == "auto"
    assert (edit.base_metric, edit.base_sha256) == (fit.metric, fit.sha256)
    # authored in the edits layer, the asset's layers untouched
    layer = A.find_edits_layer(stage)
    spec = layer.GetAttributeAtPath(f"{GOLD}.brdf:edit:roughness")
    assert spec is not None and spec.default == pytest.approx(rec.deltas["roughness"])
    assert looks.read_bytes() == looks_before
    assert asset.read_text() == root_before  # the sublayer entry was made with the fits
    info = A.provenance(prim, "edit")
    assert info["source_sha256"] == fit.sha256 and info["tool"].startswith("brdf_usd ")


def test_edits_accumulate_and_repeat_idempotently(asset):
    ops.edit_stage(asset, GOLD, hue={"specular": 30.0})
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.25})
    edits = asset.with_name("shot.edits.usda")
    before = edits.read_bytes()
    rec = ops.edit_stage(asset, GOLD, sets={"roughness": 0.25})
    assert set(rec.deltas) == {"specular", "roughness"}
    assert edits.read_bytes() == before


def test_refit_after_remeasurement_keeps_the_artists_intent(asset, tables):
    from brdf_usd.colour import hsl_offsets
    from brdf_usd.edit import edit
    from brdf_usd.measured import load
    from brdf_usd.usd.publish import publish

    fit_a = _fit(asset)
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2}, hue={"specular": 60.0})
    replace_table(asset, "gold", tables["gold_b"])  # re-measured
    ops.fit_stage(asset, ["ggx"])
    fit_b = _fit(asset)
    assert fit_b.sha256 != fit_a.sha256
    assert fit_b.params["roughness"] == pytest.approx(GOLD_B["roughness"], rel=0.03)
    stage = open_stage(asset)
    _, _, params = ops.resolve_edit(get_material(stage, GOLD))
    # the same intent on the new fit: roughness scaled by 0.2 / old roughness, hue turned +60
    assert params["roughness"] == pytest.approx(
        fit_b.params["roughness"] * 0.2 / fit_a.params["roughness"], rel=1e-6)
    dh, ds, dl = hsl_offsets(np.array(fit_b.params["specular"]), np.array(params["specular"]))
    assert (dh, ds, dl) == pytest.approx((60.0, 0.0, 0.0), abs=1e-6)
    assert params["diffuse"] == fit_b.params["diffuse"]
    # and the published table is the new measurement edited toward those parameters
    report = publish(asset, with_previews=False)
    (gold,) = [m for m in report.materials if m["material"] == GOLD]
    measured_b = load(tables["gold_b"])
    expected = edit(measured_b, fit_b.to_fit(), params, 0.0)
    assert load(gold["file"]).to_bytes() == expected.to_bytes()


def test_out_of_bounds_edit_is_refused_with_the_parameter(asset):
    with pytest.raises(ParameterValueError, match="roughness"):
        ops.edit_stage(asset, GOLD, sets={"roughness": 3.0})
    with pytest.raises(ParameterValueError, match="colour parameters"):
        ops.edit_stage(asset, GOLD, hue={"roughness": 10.0})
    with pytest.raises(StageError, match="give --material"):
        ops.edit_stage(asset, None, sets={"roughness": 0.2})


def test_edit_without_a_fit_says_what_to_run(asset):
    with pytest.raises(StageError, match=r"usdbrdf fit .* --model abc"):
        ops.edit_stage(asset, GOLD, model="abc", sets={"C": 1.0})
