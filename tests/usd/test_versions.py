"""Versioned publish: immutable vNNN folders with manifests, one pointer, no version for an
unchanged stage, --list / --prune, and tables read at most once per publish."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from brdf_usd.errors import ValidationError
from brdf_usd.files import sha256_file
from brdf_usd.usd import author as A
from brdf_usd.usd import ops
from brdf_usd.usd import versions as V
from brdf_usd.usd.publish import list_published, prune, publish
from brdf_usd.usd.stage import open_stage

from .assets import GOLD, PLASTIC, ROOT, tree, usdbrdf


def _bytes_read() -> int:
    """Bytes this process has read through read(2) and friends so far (Linux)."""
    for line in Path("/proc/self/io").read_text().splitlines():
        if line.startswith("rchar:"):
            return int(line.split()[1])
    raise AssertionError("no rchar in /proc/self/io")


def _published_file(stage_path, prim=GOLD) -> Path:
    stage = open_stage(stage_path)
    return Path(stage.GetPrimAtPath(prim).GetAttribute("brdf:published:file").Get().resolvedPath)


def test_a_change_makes_a_new_version_and_leaves_the_old_one_as_it_was(asset):
    out = asset.parent / "published"
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    first = publish(asset, with_previews=False)
    v1 = out / "v001"
    manifest = json.loads((v1 / "manifest.json").read_text())
    # the manifest lists every other file of the version with its real sha256
    assert set(manifest["files"]) == {p.name for p in v1.iterdir()} - {"manifest.json"}
    for name, entry in manifest["files"].items():
        assert sha256_file(v1 / name) == entry["sha256"]
    assert {m["material"] for m in manifest["materials"]} == {GOLD, PLASTIC}
    # finished versions are read-only
    assert not os.stat(v1).st_mode & 0o222
    assert all(not p.stat().st_mode & 0o222 for p in v1.iterdir())
    before_v1 = tree(v1)
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.25})
    second = publish(asset, with_previews=False)
    assert (first.version, second.version) == ("v001", "v002") and second.new_version
    assert tree(v1) == before_v1  # never modified
    assert _published_file(asset).parent == out / "v002"
    # the unedited material's table: a copy of the source in each version, one file on disk
    plastic = [Path(r.materials[1]["file"]) for r in (first, second)]
    assert [p.parent for p in plastic] == [v1, out / "v002"]
    assert plastic[0].name == plastic[1].name and plastic[0].samefile(plastic[1])
    # one pointer in the edits layer; switching versions is rewriting it
    stage = open_stage(asset)
    edits = A.find_edits_layer(stage)
    assert list(edits.subLayerPaths) == ["./published/v002/publish.usda"]
    assert V.point_to(stage, V.list_versions(out)[0])
    assert _published_file(asset).parent == v1
    assert list(A.find_edits_layer(open_stage(asset)).subLayerPaths) == \
        ["./published/v001/publish.usda"]
    # the working stage's own opinions (the edit) were left alone throughout
    held = open_stage(asset)
    assert A.read_edit(held.GetPrimAtPath(GOLD)).deltas["roughness"] != 0.0
    # publishing the state of v002 again points back at it, and makes nothing
    third = publish(asset, with_previews=False)
    assert third.version == "v002" and not third.new_version and third.pointed
    assert third.written == [] and [p.name for p in out.iterdir()] == ["v001", "v002"]


def test_an_unchanged_republish_reads_no_table_and_a_change_reads_one_once(asset):
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    publish(asset, with_previews=False)
    table_bytes = (asset.parent / "asset" / "tables" / "gold.binary").stat().st_size
    assert table_bytes > 10 * 2**20  # full MERL tables: a read would show
    before = _bytes_read()
    again = publish(asset, with_previews=False)
    unchanged_read = _bytes_read() - before
    assert not again.new_version
    assert unchanged_read < table_bytes / 10, unchanged_read  # layers only, no table
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.24})
    before = _bytes_read()
    changed = publish(asset, with_previews=False)
    changed_read = _bytes_read() - before
    assert changed.version == "v002"
    # the gold source is read once (validate's verdict and extract share the edited table);
    # the unedited plastic table is not read at all
    assert table_bytes <= changed_read < 1.5 * table_bytes, changed_read


def test_a_failing_material_leaves_no_version_behind(asset):
    out = asset.parent / "published"
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    publish(asset, with_previews=False)
    ops.edit_stage(asset, PLASTIC, sets={"diffuse": (0.9, 0.9, 0.9)})  # fails the gate
    before = tree(asset.parent)
    with pytest.raises(ValidationError, match="albedo"):
        publish(asset, with_previews=False)
    assert [p.name for p in out.iterdir()] == ["v001"]  # no version, no staging folder
    assert tree(asset.parent) == before  # nothing written at all


def test_list_and_prune(asset):
    out = asset.parent / "published"
    for rough in (0.2, 0.22, 0.24):
        ops.edit_stage(asset, GOLD, sets={"roughness": rough})
        publish(asset, with_previews=False)
    # a damaged manifest of an old version is reported, not a crash
    v1 = out / "v001"
    v1.chmod(0o755)
    (v1 / "manifest.json").chmod(0o644)
    (v1 / "manifest.json").write_text("{ not json")
    r = usdbrdf("publish", str(asset), "--list", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert [ln.split()[0] for ln in lines] == ["v001", "v002", "v003"]
    assert "DAMAGED" in lines[0] and "manifest unreadable" in lines[0]
    assert "manifest ok" in lines[1] and "2 material(s)" in lines[1]
    assert lines[2].endswith("<- current") and "<- current" not in lines[1]
    rows = list_published(asset)
    assert [r["ok"] for r in rows] == [False, True, True]
    # a changed file of a version is found by its sha256
    v2_table = next((out / "v002").glob("gold.*.binary"))
    (out / "v002").chmod(0o755)
    v2_table.chmod(0o644)
    with open(v2_table, "r+b") as f:
        f.seek(4096)
        f.write(b"\0\1\2\3")
    assert list_published(asset)[1]["problems"] == [f"{v2_table.name}: content changed"]
    # prune: keep the last one, and never the one the stage points at
    V.point_to(open_stage(asset), V.list_versions(out)[0])
    r = usdbrdf("publish", str(asset), "--prune", "1", "--json", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["removed"] == [str(out / "v002")]
    assert sorted(p.name for p in out.iterdir()) == ["v001", "v003"]


@pytest.mark.parametrize("args, words", [
    (("--prune", "0"), ("--prune", ">= 1")),
    (("--prune", "-2"), ("--prune", ">= 1")),
    (("--list",), ("no published versions",)),
    (("--prune", "2"), ("no published versions",)),
])
def test_bad_version_requests_are_one_line_and_change_nothing(asset, args, words):
    before = tree(asset.parent)
    r = usdbrdf("publish", str(asset), *args, cwd=ROOT)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), r.stderr
    assert "Traceback" not in r.stderr
    assert tree(asset.parent) == before


def test_a_killed_publish_staging_folder_is_removed_and_numbers_continue(asset):
    out = asset.parent / "published"
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    publish(asset, with_previews=False)
    stale = out / ".v002.99999.staging"  # what a publish killed mid-way leaves
    stale.mkdir()
    (stale / "gold.0123456789abcdef.binary").write_bytes(b"partial")
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.23})
    report = publish(asset, with_previews=False)
    assert report.version == "v002"
    assert sorted(p.name for p in out.iterdir()) == ["v001", "v002"]


@pytest.mark.gl
def test_previews_are_reused_from_the_cache_by_key(asset):
    from brdf_usd.render.context import egl_status

    ok, why = egl_status()
    if not ok:
        pytest.skip(f"no EGL context: {why}")
    out = asset.parent / "published"
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    first = publish(asset)
    assert first.previews_rendered == 2
    plastic_png = Path(first.materials[1]["preview"])
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.25})
    second = publish(asset)
    assert second.version == "v002" and second.previews_rendered == 1  # only gold's
    reused = Path(second.materials[1]["preview"])
    assert reused.parent == out / "v002" and reused.name == plastic_png.name
    assert reused.stat().st_ino == plastic_png.stat().st_ino  # linked, not rendered again
    assert Path(second.materials[0]["preview"]).name != Path(first.materials[0]["preview"]).name
    # the summary counts every file of the new version, previews included
    assert sorted(second.written) == sorted(str(p) for p in (out / "v002").iterdir())
    assert second.reused_files == 3  # plastic's PNG, EXR and table (linked from v001)
    # without previews, the same content is unchanged: no version
    third = publish(asset, with_previews=False)
    assert not third.new_version and third.version == "v002"
    # pruning v001 drops the cached preview only it used (gold's first), keeps plastic's
    cache = out / ".cache" / "previews"
    assert len(list(cache.iterdir())) == 3
    prune(asset, 1)
    assert sorted(p.name for p in out.iterdir()) == [".cache", "v002"]
    keys = {m["preview_key"] for m in json.loads((out / "v002" / "manifest.json").read_text())
            ["materials"]}
    assert {p.name for p in cache.iterdir()} == keys


def test_published_state_of_earlier_publishes_in_the_edits_layer_is_moved_out(asset):
    # what publishes before versions authored in the edits layer would hide the version's
    from pxr import Sdf, Usd, UsdMedia, UsdShade

    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    stage = open_stage(asset)
    layer = A.find_edits_layer(stage)
    with Usd.EditContext(stage, layer):
        prim = stage.GetPrimAtPath(GOLD)
        prim.CreateAttribute("brdf:published:file", Sdf.ValueTypeNames.Asset).Set(
            Sdf.AssetPath("./published/gold.0000000000000000.binary"))
        UsdShade.Shader.Define(stage, prim.GetPath().AppendChild("MeasuredBrdf"))
        UsdMedia.AssetPreviewsAPI.Apply(prim).SetDefaultThumbnails(
            UsdMedia.AssetPreviewsAPI.Thumbnails(Sdf.AssetPath("./published/old.png")))
        prim.SetCustomDataByKey("usdbrdf:published", {"recipe": "old"})
    layer.Save()
    del stage, layer, prim
    publish(asset, with_previews=False)
    assert _published_file(asset).parent == asset.parent / "published" / "v001"
    text = asset.with_name("shot.edits.usda").read_text()
    assert "brdf:published" not in text and "MeasuredBrdf" not in text
    assert "old.png" not in text and "recipe" not in text
    held = open_stage(asset)
    gold = held.GetPrimAtPath(GOLD)
    assert A.read_edit(gold).deltas["roughness"] != 0.0  # the edit stays
    assert A.provenance(gold, "edit")  # and its provenance
    assert A.provenance(gold, "published")["table_sha256"] == sha256_file(_published_file(asset))


def test_a_damaged_latest_version_is_not_trusted_and_a_new_one_is_made(asset):
    out = asset.parent / "published"
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    first = publish(asset, with_previews=False)
    v1 = out / "v001"
    v1.chmod(0o755)
    (v1 / "manifest.json").chmod(0o644)
    (v1 / "manifest.json").write_text('{"format": 1}')  # valid JSON, not a manifest
    second = publish(asset, with_previews=False)
    assert second.new_version and second.version == "v002"
    table = _published_file(asset)
    assert table.parent == out / "v002" and sha256_file(table) == first.materials[0]["sha256"]
    rows = list_published(asset)
    assert [r["ok"] for r in rows] == [False, True] and "not a usdbrdf manifest" in \
        rows[0]["problems"][0]


def test_emit_rgl_writes_the_edited_table_as_an_rgl_file_that_evaluates_to_it(asset):
    """``--emit rgl``: the RGL form of each edited table beside it, authored as
    brdf:published:rgl, evaluating to the edited table; part of what a version is made from."""
    import numpy as np

    from brdf_usd.measured import load
    from brdf_usd.measured.rgl import RglBrdf

    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2})
    plain = publish(asset, with_previews=False)
    emitted = publish(asset, with_previews=False, emit=("rgl",))
    assert emitted.new_version and emitted.version == "v002" != plain.version
    stage = open_stage(asset)
    gold = stage.GetPrimAtPath(GOLD)
    rgl_path = Path(gold.GetAttribute("brdf:published:rgl").Get().resolvedPath)
    assert rgl_path.parent == asset.parent / "published" / "v002" and rgl_path.suffix == ".bsdf"
    assert not stage.GetPrimAtPath(PLASTIC).GetAttribute("brdf:published:rgl").HasAuthoredValue()
    manifest = json.loads((rgl_path.parent / "manifest.json").read_text())
    assert manifest["files"][rgl_path.name]["sha256"] == sha256_file(rgl_path)
    rgl, table = load(rgl_path), load(_published_file(asset))
    assert isinstance(rgl, RglBrdf)
    rng = np.random.default_rng(3)
    wi = rng.normal(size=(2000, 3))
    wi[:, 2] = np.abs(wi[:, 2]) + 0.3
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo = wi * [-1, -1, 1] + rng.normal(0, 0.1, wi.shape)
    wo[:, 2] = np.abs(wo[:, 2]) + 0.2
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    ref, got = table.evaluate(wi, wo), rgl.evaluate(wi, wo)
    ok = (ref > 1e-3).all(axis=1)
    assert np.median(np.abs(got - ref)[ok] / ref[ok]) < 0.02
    # the same request again makes nothing; the RGL form is reused, not rewritten
    again = publish(asset, with_previews=False, emit=("rgl",))
    assert not again.new_version and again.version == "v002"
    with pytest.raises(Exception, match="--emit 'exr'"):
        publish(asset, with_previews=False, emit=("exr",))
    r = usdbrdf("publish", str(asset), "--emit", "exr")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
