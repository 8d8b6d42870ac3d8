"""The measured shader known to Sdr: usd-core's validators report nothing on a published stage.

The definitions are real USD shader definitions registered with the real Sdr registry; the
validators are usd-core's own (``UsdValidation``), run on a stage published by
:func:`brdf_usd.usd.publish.publish`; a wrongly typed input shows that they do check.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytest.importorskip("pxr.UsdValidation")

from pxr import Sdf, Sdr, Usd, UsdShade, UsdValidation

from brdf_usd.usd import fallbacks as F
from brdf_usd.usd.schema import register_shaders, shader_dirs

COMPLIANCE = "usdShadeValidators:ShaderSdrCompliance"


@pytest.fixture(scope="module")
def registry():
    register_shaders()
    assert register_shaders() == []  # idempotent
    return Sdr.Registry()


def _errors(stage, names=None, kinds=(UsdValidation.ValidationErrorType.Error,)):
    reg = UsdValidation.ValidationRegistry()
    validators = (reg.GetOrLoadAllValidators() if names is None
                  else [reg.GetOrLoadValidatorByName(n) for n in names])
    return [e for e in UsdValidation.ValidationContext(validators).Validate(stage)
            if e.GetType() in kinds]


def _authored_types(shader) -> dict[str, str]:
    return {i.GetBaseName(): str(i.GetTypeName()) for i in shader.GetInputs()}


def _sdr_types(node, names) -> dict[str, str]:
    return {n: str(node.GetShaderInput(n).GetTypeAsSdfType().GetSdfType()) for n in names
            if node.GetShaderInput(n) is not None}


def test_the_definitions_match_what_usdbrdf_authors(registry, tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "s.usda"))
    mat = UsdShade.Material.Define(stage, "/Looks/m").GetPrim()
    measured = F.author_measured_shader(mat, "./t.binary", "merl", "usdbrdf")
    node = registry.GetShaderNodeByIdentifier(F.MEASURED_SHADER_ID)
    assert node is not None and node.IsValid()
    authored = _authored_types(measured)
    assert authored == {"file": "asset", "format": "token"}
    assert _sdr_types(node, authored) == authored
    assert set(node.GetShaderOutputNames()) == {"surface"}
    assert list(node.GetShaderInput("format").GetOptions()) == [("merl", ""), ("rgl", "")]
    for fb in ({"diffuse": (0.0,) * 3, "specular": (0.9, 0.7, 0.3), "roughness": 0.2},
               {"diffuse": (0.5, 0.1, 0.1), "specular": (0.04,) * 3, "roughness": 0.3}):
        shader = F.author_openpbr(mat, F.openpbr_inputs(fb))
        openpbr = registry.GetShaderNodeByIdentifier(F.OPENPBR_ID)
        authored = _authored_types(shader)
        assert _sdr_types(openpbr, authored) == authored


def test_openpbr_interface_is_materialx_s(registry):
    """The fallback interface holds every input of the MaterialX nodedef, with its type."""
    mx = pytest.importorskip("MaterialX")
    doc = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), doc)
    nodedef = doc.getNodeDef(F.OPENPBR_ID)
    types = {"float": "float", "color3": "color3f", "boolean": "bool", "vector3": "vector3f"}
    stage = Usd.Stage.Open(str(shader_dirs()[1] / f"{F.OPENPBR_ID}.usda"))
    shader = UsdShade.Shader(stage.GetPrimAtPath(f"/{F.OPENPBR_ID}"))
    want = {i.getName(): types[i.getType()] for i in nodedef.getActiveInputs()}
    assert _authored_types(shader) == want


def test_a_published_stage_validates_without_errors(registry, asset):
    from brdf_usd.render.context import egl_status
    from brdf_usd.usd.publish import publish

    report = publish(asset, with_previews=egl_status()[0])
    assert report.ok
    stage = Usd.Stage.Open(str(asset))
    shaders = [p for p in stage.Traverse() if p.IsA(UsdShade.Shader)]
    assert {UsdShade.Shader(p).GetIdAttr().Get() for p in shaders} >= {
        F.MEASURED_SHADER_ID, F.OPENPBR_ID, "UsdPreviewSurface"}
    errors = _errors(stage, kinds=(UsdValidation.ValidationErrorType.Error,
                                   UsdValidation.ValidationErrorType.Warn))
    assert not errors, [(e.GetName(), e.GetMessage()) for e in errors]


def test_the_validator_sees_a_wrongly_typed_input(registry, tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "bad.usda"))
    mat = UsdShade.Material.Define(stage, "/Looks/m").GetPrim()
    shader = F.author_measured_shader(mat, "./t.binary", "merl", "usdbrdf")
    assert not _errors(stage, [COMPLIANCE])
    shader.GetPrim().RemoveProperty("inputs:format")
    shader.CreateInput("format", Sdf.ValueTypeNames.Int).Set(1)
    errors = _errors(stage, [COMPLIANCE])
    assert errors and "format" in errors[0].GetMessage()


def test_other_processes_find_the_definitions_by_environment(tmp_path):
    """Without importing brdf_usd: Sdr's filesystem discovery of the shipped folder."""
    env = {**os.environ, "PXR_SDR_FS_PLUGIN_SEARCH_PATHS": str(shader_dirs()[0]),
           "PXR_SDR_FS_PLUGIN_ALLOWED_EXTS": "usda", "TF_ENV_SETTING_ALERTS_ENABLED": "0"}
    code = ("from pxr import Sdr; n = Sdr.Registry().GetShaderNodeByIdentifier("
            f"{F.MEASURED_SHADER_ID!r}); print(n is not None and n.IsValid(), "
            "sorted(n.GetShaderInputNames()))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "['file',", "'format']"], r.stdout
