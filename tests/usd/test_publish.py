"""Publish: content-addressed tables, fallbacks, idempotence, and the reliability cases."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from brdf_usd.errors import PublishLockedError, ValidationError
from brdf_usd.files import sha256_file
from brdf_usd.usd import author as A
from brdf_usd.usd import ops
from brdf_usd.usd.lock import stage_lock
from brdf_usd.usd.publish import publish
from brdf_usd.usd.stage import get_material, open_stage

from .assets import GOLD, PLASTIC, ROOT, run_python, tree

PUBLISH = "import json, sys; from brdf_usd.pipeline import publish; " \
          "print(json.dumps(publish(%r, previews=False).to_dict()))"


def _validation_errors(stage_path):
    from pxr import Usd, UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    stage = Usd.Stage.Open(str(stage_path))
    found = UsdValidation.ValidationContext(validators).Validate(stage)
    return [(e.GetName(), e.GetMessage()) for e in found]


def _edited(asset):
    ops.edit_stage(asset, GOLD, sets={"roughness": 0.2}, hue={"specular": 60.0})
    return asset


def test_publish_regenerates_the_edited_table_and_authors_fallbacks(asset):
    import MaterialX as mx
    from pxr import UsdShade, UsdUtils

    from brdf_usd.edit import edit
    from brdf_usd.measured import load

    _edited(asset)
    source = asset.parent / "asset" / "tables" / "gold.binary"
    source_sha = sha256_file(source)
    report = publish(asset, with_previews=False)
    assert report.ok and report.unresolved == []
    gold, plastic = report.materials
    table = Path(gold["file"])
    # content-addressed <material>.<hash>.<ext> in the first version, next to the stage
    assert table.parent == asset.parent / "published" / "v001"
    assert report.version == "v001" and report.new_version
    assert table.name == f"gold.{sha256_file(table)[:16]}.binary"
    assert sha256_file(table) == gold["sha256"]
    assert sha256_file(source) == source_sha  # the source is never touched
    # the table is the differential edit of the measurement (independent recomputation)
    stage = open_stage(asset)
    m = get_material(stage, GOLD)
    base, _, params = ops.resolve_edit(m)
    expected = edit(load(source), base.to_fit(), params, 0.0)
    assert load(table).to_bytes() == expected.to_bytes()
    # unedited materials publish their measured file as it is, copied into the version
    measured = asset.parent / "asset" / "tables" / "red_plastic.binary"
    assert Path(plastic["file"]) == table.parent / f"red_plastic.{plastic['sha256'][:16]}.binary"
    assert plastic["sha256"] == sha256_file(measured) == sha256_file(plastic["file"])

    prim = stage.GetPrimAtPath(GOLD)
    assert Path(prim.GetAttribute("brdf:published:file").Get().resolvedPath) == table
    assert prim.GetAttribute("brdf:published:sha256").Get() == gold["sha256"]
    mat = UsdShade.Material(prim)
    measured_shader = mat.ComputeSurfaceSource("usdbrdf")[0]
    assert measured_shader.GetPrim().GetName() == "MeasuredBrdf"
    assert Path(measured_shader.GetInput("file").Get().resolvedPath) == table
    preview = mat.ComputeSurfaceSource()[0]
    assert preview.GetIdAttr().Get() == "UsdPreviewSurface"
    # gold is a conductor: the metallic workflow, F0 as the base colour
    assert preview.GetInput("metallic").Get() == 1.0
    assert preview.GetInput("useSpecularWorkflow").Get() == 0
    assert np.allclose(preview.GetInput("diffuseColor").Get(), params["specular"], atol=1e-6)
    assert preview.GetInput("roughness").Get() == pytest.approx(0.2, rel=1e-6)
    openpbr = mat.ComputeSurfaceSource("mtlx")[0]
    assert openpbr.GetIdAttr().Get() == "ND_open_pbr_surface_surfaceshader"
    assert openpbr.GetInput("specular_roughness").Get() == pytest.approx(0.2, rel=1e-6)
    # the sidecar MaterialX document passes MaterialX's own validation
    sidecar = Path(prim.GetAttribute("brdf:published:mtlx").Get().resolvedPath)
    doc = mx.createDocument()
    mx.readFromXmlFile(doc, str(sidecar))
    lib = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), lib)
    doc.setDataLibrary(lib)
    assert doc.validate()[0]
    assert doc.getNodes()[0].getCategory() == "open_pbr_surface"
    # every dependency of the published stage resolves
    _layers, assets, unresolved = UsdUtils.ComputeAllDependencies(str(asset))
    assert unresolved == []
    assert str(table) in {str(Path(a).resolve()) for a in assets}
    # the stage is valid USD: USD's validators find nothing but the shader ids that only a
    # renderer registers (usd-core ships no usdMtlx; usdbrdf_measured is ours)
    errors = [e for e in _validation_errors(asset) if e[0] != "MissingShaderIdInRegistry"]
    assert errors == []
    assert stage.GetRootLayer().subLayerPaths[0] == "./shot.edits.usda"
    # the edits layer points at the version through its one sublayer
    edits = A.find_edits_layer(stage)
    assert list(edits.subLayerPaths) == ["./published/v001/publish.usda"]


def test_publishing_again_writes_nothing_new(asset):
    _edited(asset)
    first = publish(asset, with_previews=False)
    v1 = asset.parent / "published" / "v001"
    # gold table, plastic's measured table, 2 sidecars, the version's layer, the measured
    # shader's definition and the manifest
    assert sorted(first.written) == sorted(str(p) for p in v1.iterdir())
    assert len(first.written) == 7
    before = tree(asset.parent)
    second = publish(asset, with_previews=False)
    assert second.written == [] and not second.new_version and second.version == "v001"
    assert tree(asset.parent) == before  # no file written, not even the edits layer
    assert [m["file"] for m in second.materials] == [m["file"] for m in first.materials]


def test_out_of_bounds_edits_fail_validation_and_nothing_is_written(asset):
    from pxr import Usd

    _edited(asset)
    stage = open_stage(asset)
    layer = A.find_edits_layer(stage)
    with Usd.EditContext(stage, layer):
        stage.GetPrimAtPath(GOLD).GetAttribute("brdf:edit:roughness").Set(5.0)  # x e^5
    layer.Save()
    del stage, layer
    result = ops.validate_stage(asset)
    assert not result["ok"]
    assert "roughness" in result["materials"][GOLD][0]
    before = tree(asset.parent)
    with pytest.raises(ValidationError, match="roughness"):
        publish(asset, with_previews=False)
    assert tree(asset.parent) == before
    assert not (asset.parent / "published").exists()


def test_implausible_edit_fails_validation(asset):
    # a white diffuse: the edited table itself reflects ~1.5x what it receives at grazing
    ops.edit_stage(asset, PLASTIC, sets={"diffuse": (0.9, 0.9, 0.9)})
    problems = ops.validate_stage(asset)["materials"][PLASTIC]
    assert any("albedo" in p for p in problems)
    with pytest.raises(ValidationError, match="albedo"):
        publish(asset, with_previews=False)


def test_read_only_output_folder(asset):
    import shutil
    import subprocess
    import sys

    _edited(asset)
    out = asset.parent / "ro"
    out.mkdir()
    out.chmod(0o555)
    cmd = [sys.executable, "-c", "from brdf_usd.cli import run; run()", "publish", str(asset),
           "--out", str(out)]
    if os.geteuid() == 0:  # root writes anywhere: drop the capabilities that allow it
        if shutil.which("setpriv") is None:
            pytest.skip("running as root without setpriv: a read-only folder cannot be made")
        cmd = ["setpriv", "--bounding-set=-dac_override,-dac_read_search,-fowner",
               "--inh-caps=-all", "--", *cmd]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert "not writable" in r.stderr and str(out) in r.stderr
    assert "Traceback" not in r.stderr
    assert list(out.iterdir()) == []
    assert not (asset.parent / "published").exists()


def test_killed_publish_leaves_no_partial_file_and_the_next_succeeds(asset):
    import subprocess
    import sys

    _edited(asset)
    out = asset.parent / "published"
    proc = subprocess.Popen([sys.executable, "-c", PUBLISH % str(asset)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    deadline = time.monotonic() + 120
    killed = False
    while time.monotonic() < deadline and proc.poll() is None:
        staging = [p for p in out.iterdir() if p.name.endswith(".staging")] \
            if out.is_dir() else []
        if staging and any(p.name.endswith(".tmp") for p in staging[0].iterdir()):
            proc.send_signal(signal.SIGKILL)  # mid-way through writing the table
            killed = True
            break
        time.sleep(0.002)
    proc.wait()
    assert killed, "the publish finished before it could be killed"
    assert not (out / "v001").exists()  # no version, not even a partial one
    report = publish(asset, with_previews=False)
    assert report.ok and report.version == "v001"
    assert [p.name for p in out.iterdir()] == ["v001"]  # the staging folder removed
    assert not [p for p in (out / "v001").iterdir() if p.name.endswith(".tmp")]
    stage = open_stage(asset)
    prim = stage.GetPrimAtPath(GOLD)
    table = Path(prim.GetAttribute("brdf:published:file").Get().resolvedPath)
    assert sha256_file(table) == prim.GetAttribute("brdf:published:sha256").Get()


def test_two_publishes_at_once_are_serialised_by_the_lock(asset):
    import subprocess
    import sys

    _edited(asset)
    procs = [subprocess.Popen([sys.executable, "-c", PUBLISH % str(asset)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              cwd=ROOT) for _ in range(2)]
    results = [p.communicate(timeout=180) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [r[1] for r in results]
    reports = [json.loads(r[0]) for r in results]
    # one did the work; the other waited for the lock and found nothing left to do
    assert sorted(len(r["written"]) for r in reports) == [0, 7]
    assert {r["version"] for r in reports} == {"v001"}
    assert reports[0]["materials"][0]["file"] == reports[1]["materials"][0]["file"]
    out = asset.parent / "published"
    assert [p.name for p in out.iterdir()] == ["v001"]
    stage = open_stage(asset)
    prim = stage.GetPrimAtPath(GOLD)
    table = Path(prim.GetAttribute("brdf:published:file").Get().resolvedPath)
    assert sha256_file(table) == prim.GetAttribute("brdf:published:sha256").Get()


def test_a_held_lock_times_out_with_a_clear_error(asset):
    with stage_lock(asset), pytest.raises(PublishLockedError, match="another publish"):
        publish(asset, wait=0.2, with_previews=False)


def test_missing_table_stops_publish_naming_prim_and_path(asset):
    (asset.parent / "asset" / "tables" / "red_plastic.binary").unlink()
    with pytest.raises(ValidationError) as exc:
        publish(asset, with_previews=False)
    assert PLASTIC in str(exc.value) and "./tables/red_plastic.binary" in str(exc.value)
    assert not (asset.parent / "published").exists()


def test_import_is_fast_enough():
    r = run_python("import time; t = time.perf_counter(); import brdf_usd; "
                   "print(time.perf_counter() - t)")
    assert r.returncode == 0, r.stderr
    assert float(r.stdout) < 2.0  # the figure (<= 0.5 s) is a bench case; this catches regressions


@pytest.mark.gl
def test_publish_writes_previews_linked_from_each_material(asset):
    from pxr import UsdMedia

    from brdf_usd.render.context import egl_status

    ok, why = egl_status()
    if not ok:
        pytest.skip(f"no EGL context: {why}")
    _edited(asset)
    report = publish(asset)
    stage = open_stage(asset)
    for m in report.materials:
        png = Path(m["preview"])
        assert png.is_file() and png.parent == asset.parent / "published" / "v001"
        api = UsdMedia.AssetPreviewsAPI(stage.GetPrimAtPath(m["material"]))
        thumb = api.GetDefaultThumbnails().defaultImage
        assert Path(thumb.resolvedPath) == png
    before = tree(asset.parent)
    assert publish(asset).written == []
    assert tree(asset.parent) == before  # previews are content-addressed too


def test_an_edit_waits_for_a_running_publish(asset):
    import subprocess
    import sys

    edits = asset.with_name("shot.edits.usda")
    code = ("from brdf_usd.usd import ops; import brdf_usd.edit, brdf_usd.fit; "
            "print('ready', flush=True); "
            f"ops.edit_stage({str(asset)!r}, {GOLD!r}, sets={{'roughness': 0.21}})")
    with stage_lock(asset):  # a publish holds the stage
        before = edits.read_bytes()
        proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(1.5)
        assert proc.poll() is None  # still waiting for the lock
        assert edits.read_bytes() == before
    assert proc.wait(timeout=120) == 0, proc.stderr.read()
    stage = open_stage(asset)
    edit = A.read_edit(stage.GetPrimAtPath(GOLD))
    assert edit is not None and "roughness" in edit.deltas
