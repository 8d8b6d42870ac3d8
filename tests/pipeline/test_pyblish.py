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
    "ExtractUsdBrdfPreview": 2.1, "IntegrateUsdBrdfStage": 3.0,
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


def test_one_plugin_per_file_each_with_hosts(registered):
    import pyblish.api

    per_file = {}
    for f in sorted(registered.glob("*.py")):
        module = {"__name__": f.stem}
        exec(compile(f.read_text(), str(f), "exec"), module)
        per_file[f.name] = sorted(n for n, v in module.items() if isinstance(v, type)
                                  and issubclass(v, pyblish.api.Plugin)
                                  and v.__module__ == f.stem)
    assert all(len(names) == 1 for names in per_file.values()), per_file
    assert sorted(n for names in per_file.values() for n in names) == sorted(PLUGINS)
    # brdf_usd.pipeline registers exactly these (pyblish's own plugin folder aside)
    ours = {p.__name__: p for p in pyblish.api.discover() if p.__name__ in PLUGINS}
    assert set(ours) == set(PLUGINS)
    for plugin in ours.values():
        assert {"python", "shell", "usdbrdf"} <= set(plugin.hosts)


def _publish(stage_path, out=None):
    import pyblish.api
    import pyblish.util

    context = pyblish.api.Context()
    context.data["currentFile"] = str(stage_path)  # as a host integration sets it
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
    # instances carry plain data only (JSON round trip), no Python objects
    for i in context:
        assert json.loads(json.dumps(i.data)) == i.data
        assert i.data["stagePath"] == str(asset)
    stage = open_stage(asset)
    prim = stage.GetPrimAtPath(GOLD)
    table = Path(prim.GetAttribute("brdf:published:file").Get().resolvedPath)
    assert table.parent == asset.parent / "published" / "v001"
    assert table.name == f"gold.{sha256_file(table)[:16]}.binary"
    assert sha256_file(table) == prim.GetAttribute("brdf:published:sha256").Get()
    assert context.data["usdbrdfReport"].unresolved == []
    assert context.data["usdbrdfVersion"]["version"] == "v001"
    # representations: every published file of the material, with its real sha256
    reps = {r["name"]: r for r in instances[GOLD].data["representations"]}
    assert set(reps) == {"table", "mtlx"}
    assert reps["table"]["path"] == str(table) and reps["table"]["ext"] == "binary"
    for r in reps.values():
        assert r["publishedPath"] == r["path"] and Path(r["path"]).name == r["files"]
        assert sha256_file(r["path"]) == r["sha256"]
        # extracted into the publish's own staging folder, which the integrator moved
        staging = Path(r["stagingDir"])
        assert staging != table.parent and staging.parent == table.parent.parent
        assert not staging.exists()
    plastic = {r["name"]: r for r in instances[PLASTIC].data["representations"]}
    source = asset.parent / "asset" / "tables" / "red_plastic.binary"
    assert Path(plastic["table"]["path"]).parent == table.parent  # copied into the version
    assert plastic["table"]["sha256"] == sha256_file(source)
    # the same stage through the plain hook: identical result, nothing new to write
    from brdf_usd.pipeline import publish

    report = publish(asset, previews=False)
    assert report.written == [] and report.version == "v001"
    assert report.materials[0]["file"] == str(table)
    # and through Pyblish again: no new version, the representations of the current one
    again = _publish(asset)
    assert [r["error"] for r in again.data["results"] if r["error"]] == []
    assert not again.data["usdbrdfVersion"]["new"]
    assert [p.name for p in (asset.parent / "published").iterdir()] == ["v001"]
    reps = {r["name"]: r for i in again if i.data["primPath"] == GOLD
            for r in i.data["representations"]}
    assert reps["table"]["path"] == str(table)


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
    assert report["ok"] and len(report["written"]) == 7 and report["version"] == "v001"
    gold = report["materials"][0]
    assert gold["material"] == GOLD and gold["edited"]
    assert gold["params"]["roughness"] == pytest.approx(0.22)


@pytest.mark.gl
def test_pyblish_previews_are_representations_and_come_from_the_cache(asset, registered):
    import pyblish.api
    import pyblish.util

    from brdf_usd.render.context import egl_status

    ok, why = egl_status()
    if not ok:
        pytest.skip(f"no EGL context: {why}")
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})

    def run():
        context = pyblish.api.Context()
        context.data["currentFile"] = str(asset)
        pyblish.util.publish(context)
        assert [r["error"] for r in context.data["results"] if r["error"]] == []
        return context

    first = run()
    reps = {r["name"]: r for i in first if i.data["primPath"] == GOLD
            for r in i.data["representations"]}
    assert set(reps) == {"table", "mtlx", "preview", "previewExr"}
    assert reps["preview"]["ext"] == "png" and reps["previewExr"]["ext"] == "exr"
    for r in reps.values():
        assert sha256_file(r["path"]) == r["sha256"]
    assert first.data["usdbrdfReport"].previews_rendered == 2
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.23})
    second = run()
    assert second.data["usdbrdfVersion"]["version"] == "v002"
    assert second.data["usdbrdfReport"].previews_rendered == 1  # plastic's came from the cache


class _StagedProbe:
    """A Pyblish plugin (made in the test) that records, just before the integrator, where
    each representation is and whether it is there: what an integrator of a studio sees."""

    @staticmethod
    def make(seen: list):
        import pyblish.api

        class ProbeStaged(pyblish.api.InstancePlugin):
            order = pyblish.api.IntegratorOrder - 0.1
            families = ["usdbrdf.material"]  # noqa: RUF012 (pyblish's own convention)

            def process(self, instance):
                for r in instance.data["representations"]:
                    path = Path(r["stagingDir"]) / r["files"]
                    seen.append((r["name"], str(path), path.is_file(), r.get("publishedPath")))

        return ProbeStaged


def test_extractors_stage_files_that_the_integrator_moves_into_the_version(asset, registered):
    import pyblish.api

    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    seen: list = []
    probe = _StagedProbe.make(seen)
    pyblish.api.register_plugin(probe)
    try:
        context = _publish(asset)
    finally:
        pyblish.api.deregister_plugin(probe)
    assert [r["error"] for r in context.data["results"] if r["error"]] == []
    version = Path(context.data["usdbrdfVersion"]["folder"])
    assert {name for name, *_ in seen} == {"table", "mtlx"} and len(seen) == 4
    for _, staged, existed, published in seen:
        assert existed and published is None  # in the staging folder, not yet published
        assert Path(staged).parent != version and (version / Path(staged).name).is_file()


def _two_failing(asset):
    """Both materials' measured files replaced after their fits: two validation failures."""
    tables = asset.parent / "asset" / "tables"
    for name in ("gold", "red_plastic"):
        data = bytearray((tables / f"{name}.binary").read_bytes())
        data[-8:] = bytes(8)  # one coefficient changed: the fit's hash no longer matches
        (tables / f"{name}.binary").unlink()
        (tables / f"{name}.binary").write_bytes(bytes(data))


@pytest.mark.parametrize("flags", [["--pyblish"], ["--pyblish", "-q"], []])
def test_a_failed_publish_says_each_material_once_and_json_still_parses(asset, flags):
    from tests.usd.assets import usdbrdf

    _two_failing(asset)
    quiet = ["-q"] if "-q" in flags else []
    args = [*quiet, "publish", str(asset), *[f for f in flags if f != "-q"], "--json",
            "--no-previews"]
    r = usdbrdf(*args, cwd=ROOT, env={**os.environ})
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert [line.split(": ")[2] for line in lines] == [GOLD, PLASTIC], r.stderr
    assert all(line.startswith("usdbrdf: error: ") for line in lines)
    report = json.loads(r.stdout)
    assert report["ok"] is False and [e.split(":")[0] for e in report["errors"]] == [GOLD, PLASTIC]
    assert not (asset.parent / "published").exists()
