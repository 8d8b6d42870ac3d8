"""The codeless usdBrdf schema: generated files up to date, registered on import, from a wheel."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile

import pytest

from .assets import ROOT, run_python

SCHEMAS = ROOT / "schemas"


def test_generated_files_are_not_stale(tmp_path):
    # usdGenSchema keeps the non-generated keys of an existing plugInfo.json (paths, type), so
    # regenerating over a copy of the committed one must reproduce both files exactly.
    shutil.copy(SCHEMAS / "plugInfo.json", tmp_path / "plugInfo.json")
    r = subprocess.run([sys.executable, "-m", "pxr.Usd.usdGenSchema", "-q",
                        str(SCHEMAS / "schema.usda"), str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for name in ("generatedSchema.usda", "plugInfo.json"):
        assert (tmp_path / name).read_text() == (SCHEMAS / name).read_text(), (
            f"schemas/{name} is stale: run python -m pxr.Usd.usdGenSchema schemas/schema.usda "
            "schemas/")


APPLY = """
import brdf_usd
from pxr import Usd, UsdShade
stage = Usd.Stage.CreateInMemory()
prim = UsdShade.Material.Define(stage, "/Looks/gold").GetPrim()
assert prim.ApplyAPI("MeasuredBrdfAPI")
assert prim.ApplyAPI("BrdfFitAPI", "ggx") and prim.ApplyAPI("BrdfFitAPI", "abc")
assert prim.ApplyAPI("BrdfEditAPI")
names = set(prim.GetPropertyNames())
shader = UsdShade.Shader.Define(stage, "/Looks/gold/s").GetPrim()
print(brdf_usd.__file__)
print(sorted(n for n in names if n.startswith("brdf:")))
print(prim.GetAttribute("brdf:measured:format").Get(),
      prim.GetAttribute("brdf:fit:abc:metric").Get())
print(shader.CanApplyAPI("MeasuredBrdfAPI")[0])
"""


def test_applying_the_api_works_in_a_fresh_process():
    r = run_python(APPLY, cwd=ROOT.parent)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    attrs = eval(lines[1])
    for name in ("brdf:measured:file", "brdf:measured:format", "brdf:measured:sha256",
                 "brdf:fit:ggx:metric", "brdf:fit:ggx:error", "brdf:fit:ggx:sha256",
                 "brdf:fit:abc:metric", "brdf:edit:model", "brdf:edit:blend",
                 "brdf:edit:base:sha256", "brdf:published:file", "brdf:published:sha256"):
        assert name in attrs
    assert lines[2] == "merl log"  # schema fallbacks come from generatedSchema.usda
    assert lines[3] == "False"  # MeasuredBrdfAPI applies to Materials only


def test_without_registration_the_api_is_unknown():
    # The same script with the schema registry built before brdf_usd is imported: USD ignores
    # plugins registered after that, which is why brdf_usd registers at import.
    late = "from pxr import Usd\nUsd.SchemaRegistry()\n" + APPLY
    r = run_python(late, cwd=ROOT.parent)
    assert r.returncode != 0
    assert "MeasuredBrdfAPI" in r.stderr


def test_plugin_path_for_a_dcc(tmp_path):
    # A DCC that never imports brdf_usd finds the schema through PXR_PLUGINPATH_NAME.
    folder = run_python("import brdf_usd.usd.schema as s; print(s.schema_dir())").stdout.strip()
    code = APPLY.replace("import brdf_usd\n", "").replace("print(brdf_usd.__file__)", "print()")
    r = run_python(code, env={"PXR_PLUGINPATH_NAME": folder, "PYTHONPATH": ""}, cwd=tmp_path)
    assert r.returncode == 0, r.stderr


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                        "-q", "-w", str(out), str(ROOT)], capture_output=True, text=True,
                       timeout=300)
    if r.returncode != 0:
        pytest.fail(f"building the wheel failed: {r.stderr[-2000:]}")
    (path,) = out.glob("brdf_usd-*.whl")
    return path


def test_wheel_ships_schema_and_plugins(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("brdf_usd/_data/schemas/plugInfo.json",
                 "brdf_usd/_data/schemas/generatedSchema.usda",
                 "brdf_usd/_data/schemas/schema.usda",
                 "brdf_usd/_data/pipeline/collect_usdbrdf.py",
                 "brdf_usd/_data/pipeline/validate_usdbrdf_material.py",
                 "brdf_usd/_data/pipeline/validate_usdbrdf_output.py",
                 "brdf_usd/_data/pipeline/extract_usdbrdf_lock.py",
                 "brdf_usd/_data/pipeline/extract_usdbrdf_table.py",
                 "brdf_usd/_data/pipeline/extract_usdbrdf_preview.py",
                 "brdf_usd/_data/pipeline/integrate_usdbrdf.py"):
        assert name in names


def test_registration_from_the_installed_wheel(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = (
        f"import sys; sys.path.insert(0, {str(site)!r})\n" + APPLY
        + "import brdf_usd.usd.schema as s, brdf_usd.pipeline as p\n"
        "print(s.schema_dir()); print(p.plugin_dir())\n"
    )
    r = run_python(code, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0].startswith(str(site))  # the wheel's package, not the checkout's
    assert lines[-2] == str(site / "brdf_usd" / "_data" / "schemas")
    assert lines[-1] == str(site / "brdf_usd" / "_data" / "pipeline")


def test_import_does_not_load_heavy_modules():
    r = run_python("import sys, brdf_usd; print(sorted(m for m in ('pxr.Usd', 'numba', "
                   "'MaterialX', 'pyblish', 'scipy') if m in sys.modules))")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
