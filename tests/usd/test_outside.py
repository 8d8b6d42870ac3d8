"""Published products used from outside the project, as a studio would use them.

Every layer we write passes usd-core's own validators on its own; a process with usd-core and
nothing of ours reads the published stage as plain materials and meshes; ``usdbrdf env`` gives
such a process our schemas and shader definitions; a version folder copied elsewhere still
resolves everything it references. The processes are real subprocesses that import nothing of
ours (checked: ``brdf_usd`` is not in their ``sys.modules``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pxr.UsdValidation")

from brdf_usd.files import sha256_file
from brdf_usd.usd import ops
from brdf_usd.usd.publish import publish

from .assets import GOLD, PLASTIC, ROOT, copy_asset, session_fitted_asset, session_tables, usdbrdf

#: Run in a bare process: every usd-core validator on a stage, as JSON on stdout.
VALIDATE = """
import json, sys
from pxr import Usd, UsdValidation
stage = Usd.Stage.Open(sys.argv[1])
validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
found = UsdValidation.ValidationContext(validators).Validate(stage)
print(json.dumps({"errors": [[str(e.GetType()).rsplit(".", 1)[-1], e.GetName(), e.GetMessage()]
                             for e in found],
                  "ours_imported": "brdf_usd" in sys.modules}))
"""

#: Run in a bare process: what a reader without our code sees of the published stage.
READ = """
import json, sys
from pxr import Usd, UsdGeom, UsdShade, Sdr
stage = Usd.Stage.Open(sys.argv[1])
out = {"materials": {}, "gprims": {}, "sdr": {}}
for prim in stage.Traverse():
    if prim.IsA(UsdShade.Material):
        mat = UsdShade.Material(prim)
        surface = mat.ComputeSurfaceSource()[0]
        measured = mat.ComputeSurfaceSource("usdbrdf")[0]
        node = measured.GetShaderNodeForSourceType("usdbrdf") if measured else None
        out["materials"][str(prim.GetPath())] = {
            "schemas": list(prim.GetAppliedSchemas()),
            "surface": surface.GetIdAttr().Get() if surface else None,
            "measured_node": node and [node.GetSourceType(), sorted(node.GetShaderInputNames())],
        }
    elif prim.IsA(UsdGeom.Gprim):
        bound = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
        out["gprims"][str(prim.GetPath())] = str(bound.GetPath()) if bound else None
for ident in ("usdbrdf_measured", "ND_open_pbr_surface_surfaceshader"):
    node = Sdr.Registry().GetShaderNodeByIdentifier(ident)
    out["sdr"][ident] = node is not None and node.IsValid()
out["ours_imported"] = "brdf_usd" in sys.modules
print(json.dumps(out))
"""


def bare_env(**extra: str) -> dict:
    """An environment with nothing of ours: no PXR_*/TF_* variables, no PYTHONPATH."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PXR_", "TF_")) and k != "PYTHONPATH"}
    return {**env, **extra}


def bare_python(code: str, *args: str, env: dict | None = None, cwd=None) -> dict:
    r = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                       text=True, env=env or bare_env(), timeout=180, cwd=cwd)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out.pop("ours_imported") is False
    return out


@pytest.fixture(scope="module")
def published(tmp_path_factory):
    """The demo asset with gold edited and red_plastic unedited, published (no previews)."""
    stage = copy_asset(session_fitted_asset(tmp_path_factory),
                       tmp_path_factory.mktemp("outside") / "asset")
    ops.edit_stage(stage, GOLD, sets={"roughness": 0.2})
    report = publish(stage, with_previews=False)
    assert report.ok
    return stage, Path(report.version_dir), report


@pytest.fixture(scope="module")
def env_vars():
    """``usdbrdf env --json``, run as the user runs it."""
    r = usdbrdf("env", "--json", env=bare_env(PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["variables"]


# -- every layer we write, on its own --------------------------------------------------------


def _layer_errors(path: Path) -> list:
    from pxr import Usd, UsdValidation

    from brdf_usd.usd.schema import register_shaders

    register_shaders()
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    stage = Usd.Stage.Open(str(path))
    return [(e.GetName(), e.GetMessage())
            for e in UsdValidation.ValidationContext(validators).Validate(stage)]


def test_every_layer_we_write_validates_on_its_own(published, tmp_path, tmp_path_factory):
    from pxr import Sdf, Usd, UsdGeom

    from brdf_usd.library.build import build_library

    stage_path, version, _ = published
    library = tmp_path / "library.usda"
    build_library([session_tables(tmp_path_factory)["gold"].parent], library, workers=1, bar=False)
    edits = stage_path.with_name(f"{stage_path.stem}.edits.usda")
    for layer in (version / "publish.usda", edits, library):
        assert _layer_errors(layer) == [], layer
    # sublayers say what the stage they belong to says
    stage = Usd.Stage.Open(str(stage_path))
    for layer in (version / "publish.usda", edits):
        spec = Sdf.Layer.FindOrOpen(str(layer))
        assert spec.defaultPrim == stage.GetDefaultPrim().GetName()
        assert spec.pseudoRoot.GetInfo("metersPerUnit") == UsdGeom.GetStageMetersPerUnit(stage)
        assert spec.pseudoRoot.GetInfo("upAxis") == UsdGeom.GetStageUpAxis(stage)


def test_the_validators_do_flag_a_layer_without_metadata(tmp_path):
    layer = tmp_path / "bare.usda"
    layer.write_text('#usda 1.0\nover "World"\n{\n}\n')
    names = {name for name, _ in _layer_errors(layer)}
    assert {"MissingDefaultPrim", "MissingMetersPerUnitMetadata",
            "MissingUpAxisMetadata"} <= names


# -- a bare process: usd-core and nothing of ours ------------------------------------------


def test_a_bare_process_reads_plain_materials_and_meshes(published):
    stage_path, _, _ = published
    seen = bare_python(READ, stage_path)
    assert set(seen["materials"]) == {GOLD, PLASTIC}
    for m in seen["materials"].values():
        assert m["surface"] == "UsdPreviewSurface"
        assert not {"MeasuredBrdfAPI", "BrdfEditAPI"} & set(m["schemas"])  # unknown: dropped
        # the measured shader names its definition, inside the version: usd-core parses it
        assert m["measured_node"] == ["usdbrdf", ["file", "format"]]
    assert seen["gprims"] and set(seen["gprims"].values()) == {GOLD, PLASTIC}
    assert seen["sdr"] == {"usdbrdf_measured": False, "ND_open_pbr_surface_surfaceshader": False}


def test_a_bare_process_validates_all_but_the_materialx_node(published):
    """usd-core has no MaterialX: its Sdr cannot know ND_open_pbr_surface_surfaceshader, the
    one documented error per material (docs/dcc.md); nothing else, no warnings."""
    stage_path, _, _ = published
    found = bare_python(VALIDATE, stage_path)["errors"]
    assert found, "the OpenPBR node is expected to be unknown to a bare usd-core"
    for kind, name, message in found:
        assert (kind, name) == ("Error", "MissingShaderIdInRegistry"), message
        assert "'ND_open_pbr_surface_surfaceshader'" in message and "/OpenPBRSurface>" in message
    assert len(found) == 2  # one per material


# -- usdbrdf env ---------------------------------------------------------------------------


def test_after_usdbrdf_env_a_bare_process_sees_schemas_and_shaders(published, env_vars):
    stage_path, _, _ = published
    env = bare_env(**env_vars)
    seen = bare_python(READ, stage_path, env=env)
    gold = seen["materials"][GOLD]
    assert {"MeasuredBrdfAPI", "BrdfFitAPI:ggx", "BrdfEditAPI"} <= set(gold["schemas"])
    assert seen["sdr"] == {"usdbrdf_measured": True, "ND_open_pbr_surface_surfaceshader": True}
    assert bare_python(VALIDATE, stage_path, env=env)["errors"] == []


@pytest.mark.parametrize("shell", ["sh", "csh"])
def test_the_eval_step_in_a_shell(published, shell, tmp_path):
    exe = shutil.which("tcsh" if shell == "csh" else "sh") or shutil.which(shell)
    if exe is None:
        pytest.skip(f"no {shell} on this machine")
    stage_path, _, _ = published
    script = tmp_path / "read.py"
    script.write_text(READ)
    cmd = f"{sys.executable} -c 'from brdf_usd.cli import run; run()' env"
    step = (f'eval "$({cmd})"' if shell == "sh" else f"eval `{cmd} --csh`")
    env = bare_env()
    r = subprocess.run([exe, "-c", f"{step} && env PYTHONPATH= {sys.executable} {script} "
                        f"{stage_path}"], capture_output=True, text=True, timeout=180,
                       env={**env, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    seen = json.loads(r.stdout)
    assert seen["ours_imported"] is False
    assert seen["sdr"] == {"usdbrdf_measured": True, "ND_open_pbr_surface_surfaceshader": True}
    assert "MeasuredBrdfAPI" in seen["materials"][GOLD]["schemas"]


def test_usdbrdf_env_prepends_once(env_vars):
    again = usdbrdf("env", "--json", env={**bare_env(PYTHONPATH=str(ROOT)), **env_vars})
    assert json.loads(again.stdout)["variables"] == env_vars
    theirs = usdbrdf("env", "--json", env=bare_env(PYTHONPATH=str(ROOT),
                                                   PXR_PLUGINPATH_NAME="/studio/plugins"))
    value = json.loads(theirs.stdout)["variables"]["PXR_PLUGINPATH_NAME"]
    assert value.split(os.pathsep) == [env_vars["PXR_PLUGINPATH_NAME"], "/studio/plugins"]


def test_usdbrdf_env_on_a_broken_install_names_what_is_missing(tmp_path):
    """A copy of the package without its schema folder (as a wheel that lost its data)."""
    shutil.copytree(ROOT / "brdf_usd", tmp_path / "brdf_usd",
                    ignore=shutil.ignore_patterns("__pycache__", "_data"))
    r = subprocess.run([sys.executable, "-c", "from brdf_usd.cli import run; run()", "env"],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path,
                       env=bare_env(PYTHONPATH=str(tmp_path)))
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "broken installation" in lines[0] and "plugInfo.json" in lines[0]


# -- a version folder, moved on its own ----------------------------------------------------


def test_a_copied_version_folder_resolves_everything(published, tmp_path):
    from pxr import Usd, UsdShade, UsdUtils

    _, version, report = published
    moved = tmp_path / "elsewhere" / version.name
    shutil.copytree(version, moved)
    layers, assets, unresolved = UsdUtils.ComputeAllDependencies(str(moved / "publish.usda"))
    assert unresolved == []
    for path in [lay.realPath for lay in layers] + list(assets):
        assert Path(path).resolve().is_relative_to(moved.resolve()), path
    manifest = json.loads((moved / "manifest.json").read_text())
    assert {Path(a).name for a in assets} <= set(manifest["files"])
    # both tables (the edited one and the unedited measurement) are in it, as published
    stage = Usd.Stage.Open(str(moved / "publish.usda"))
    for entry in manifest["materials"]:
        shader = UsdShade.Shader(stage.GetPrimAtPath(f"{entry['material']}/MeasuredBrdf"))
        table = Path(shader.GetInput("file").Get().resolvedPath)
        assert table.parent == moved.resolve() and table.name == entry["table"]
        assert sha256_file(table) == entry["table_sha256"]
    unedited = next(m for m in report.materials if not m["edited"])
    assert Path(unedited["file"]).parent == version


def test_an_unedited_source_keeps_its_mode(published):
    """The version is read-only; its copy of an unedited table is not a link to the source."""
    stage_path, _, report = published
    unedited = next(m for m in report.materials if not m["edited"])
    source = stage_path.parent / "asset" / "tables" / "red_plastic.binary"
    assert os.access(source, os.W_OK)
    assert not Path(unedited["file"]).samefile(source)
