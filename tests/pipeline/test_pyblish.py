"""The publish as real Pyblish plugins (pyblish.util.publish on real stages)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from brdf_usd.errors import ValidationError
from brdf_usd.files import sha256_file
from brdf_usd.usd import author as A
from brdf_usd.usd import ops
from brdf_usd.usd.stage import open_stage
from tests.usd.assets import GOLD, PLASTIC, ROOT, run_python, tree

PLUGINS = {
    "CollectUsdBrdfMaterials": 0.0, "ValidateUsdBrdfMaterial": 1.0,
    "ValidateUsdBrdfOutput": 1.0, "ExtractUsdBrdfLock": 1.9, "ExtractUsdBrdfTable": 2.0,
    "IntegrateUsdBrdfStage": 3.0,
}


@pytest.fixture
def registered():
    import pyblish.api

    from brdf_usd.pipeline import register_pyblish

    folder = register_pyblish()
    yield folder
    pyblish.api.deregister_plugin_path(str(folder))


def test_plugins_found_through_pyblishpluginpath():
    from brdf_usd.pipeline import plugin_dir

    code = ("import json, pyblish.api; print(json.dumps({p.__name__: [p.order, "
            "list(getattr(p, 'families', []))] for p in pyblish.api.discover()}))")
    r = run_python(code, env={"PYBLISHPLUGINPATH": str(plugin_dir())})
    assert r.returncode == 0, r.stderr
    found = json.loads(r.stdout)
    for name, order in PLUGINS.items():
        assert found[name][0] == pytest.approx(order)
    assert found["ExtractUsdBrdfTable"][1] == ["usdbrdf.material"]
    assert found["ValidateUsdBrdfMaterial"][1] == ["usdbrdf.material"]


def _publish(stage_path, out=None):
    import pyblish.api
    import pyblish.util

    context = pyblish.api.Context()
    context.data["usdbrdfStage"] = str(stage_path)
    if out is not None:
        context.data["usdbrdfOut"] = str(out)
    context.data["usdbrdfPreviews"] = False
    pyblish.util.publish(context)
    return context


def test_pyblish_publish_of_a_real_stage(asset, registered):
    ops.edit_stage(asset, GOLD, hue={"specular": 60.0})
    context = _publish(asset)
    results = context.data["results"]
    assert [r["error"] for r in results if r["error"]] == []
    ran = [r["plugin"].__name__ for r in results]
    assert ran.index("CollectUsdBrdfMaterials") < ran.index("ValidateUsdBrdfMaterial") \
        < ran.index("ExtractUsdBrdfTable") < ran.index("IntegrateUsdBrdfStage")
    instances = {i.data["primPath"]: i for i in context}
    assert set(instances) == {GOLD, PLASTIC}
    assert {i.data["family"] for i in context} == {"usdbrdf.material"}
    stage = open_stage(asset)
    prim = stage.GetPrimAtPath(GOLD)
    table = Path(prim.GetAttribute("brdf:published:file").Get().resolvedPath)
    assert table.parent == asset.parent / "published"
    assert table.name == f"gold.{sha256_file(table)[:16]}.binary"
    assert sha256_file(table) == prim.GetAttribute("brdf:published:sha256").Get()
    assert context.data["usdbrdfReport"].unresolved == []
    # the same stage through the plain hook: identical result, nothing new to write
    from brdf_usd.pipeline import publish

    report = publish(asset, previews=False)
    assert report.written == []
    assert report.materials[0]["file"] == str(table)


def test_a_failing_validator_stops_the_publish_before_anything_is_written(asset, registered):
    from pxr import Usd

    ops.edit_stage(asset, GOLD, hue={"specular": 60.0})
    stage = open_stage(asset)
    layer = A.find_edits_layer(stage)
    with Usd.EditContext(stage, layer):
        stage.GetPrimAtPath(GOLD).GetAttribute("brdf:edit:specular").Set((60.0, 0.0, 2.0))
    layer.Save()
    del stage, layer
    before = tree(asset.parent)
    context = _publish(asset)
    results = context.data["results"]
    failed = [r["plugin"].__name__ for r in results if r["error"]]
    assert failed == ["ValidateUsdBrdfMaterial"]
    assert "specular" in str(next(r["error"] for r in results if r["error"]))
    ran = {r["plugin"].__name__ for r in results}
    assert not ran & {"ExtractUsdBrdfLock", "ExtractUsdBrdfTable", "IntegrateUsdBrdfStage"}
    assert tree(asset.parent) == before
    assert not (asset.parent / "published").exists()
    from brdf_usd.pipeline import publish_pyblish

    with pytest.raises(ValidationError, match="specular"):
        publish_pyblish(asset, previews=False)


@pytest.mark.slow
def test_cli_publish_through_pyblish(asset):
    from tests.usd.assets import usdbrdf

    ops.edit_stage(asset, GOLD, sets={"roughness": 0.22})
    r = usdbrdf("publish", str(asset), "--pyblish", "--json", "--no-previews", cwd=ROOT,
                env={**os.environ})
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["ok"] and len(report["written"]) == 3
    gold = report["materials"][0]
    assert gold["material"] == GOLD and gold["edited"]
    assert gold["params"]["roughness"] == pytest.approx(0.22)
