"""Finding measured materials across composition arcs; the errors for missing things."""

from __future__ import annotations

from pathlib import Path

import pytest

import brdf_usd  # noqa: F401  (registers the schema)
from brdf_usd.errors import PrimNotFoundError, StageError
from brdf_usd.usd import ops
from brdf_usd.usd.build import define_measured_material
from brdf_usd.usd.stage import find_materials, get_material, open_stage


def _layer_with_material(path: Path, prim: str, name: str, table: str):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    scope = UsdGeom.Scope.Define(stage, prim).GetPrim()
    stage.SetDefaultPrim(stage.GetPrimAtPath("/" + prim.strip("/").split("/")[0]))
    define_measured_material(scope, name, table)
    stage.GetRootLayer().Save()


@pytest.fixture
def composed(tmp_path):
    """Root layer with a sublayer, a reference and a payload, each from its own folder with its
    own relative table path."""
    from pxr import Usd

    for sub in ("sub", "ref", "pay"):
        (tmp_path / sub / "t").mkdir(parents=True)
        (tmp_path / sub / "t" / f"{sub}.binary").write_bytes(b"x")
    _layer_with_material(tmp_path / "sub" / "sub.usda", "/World/LooksA", "from_sublayer",
                         "./t/sub.binary")
    _layer_with_material(tmp_path / "ref" / "ref.usda", "/Looks", "from_reference",
                         "t/ref.binary")
    _layer_with_material(tmp_path / "pay" / "pay.usda", "/Looks", "from_payload",
                         "./t/pay.binary")
    stage = Usd.Stage.CreateNew(str(tmp_path / "root.usda"))
    stage.GetRootLayer().subLayerPaths.append("./sub/sub.usda")
    stage.DefinePrim("/World/LooksB").GetReferences().AddReference("./ref/ref.usda")
    stage.DefinePrim("/World/LooksC").GetPayloads().AddPayload("./pay/pay.usda")
    stage.GetRootLayer().Save()
    return tmp_path


def test_materials_found_across_sublayers_references_payloads(composed):
    stage = open_stage(composed / "root.usda")
    found = {m.path: m for m in find_materials(stage)}
    assert set(found) == {"/World/LooksA/from_sublayer", "/World/LooksB/from_reference",
                          "/World/LooksC/from_payload"}
    # each asset path resolves relative to the layer that authored it, not to the root
    for path, folder in (("/World/LooksA/from_sublayer", "sub"),
                         ("/World/LooksB/from_reference", "ref"),
                         ("/World/LooksC/from_payload", "pay")):
        m = found[path]
        assert m.file == composed / folder / "t" / f"{folder}.binary"
        assert Path(m.layer).resolve() == (composed / folder / f"{folder}.usda").resolve()


def test_missing_table_names_prim_and_path(composed):
    (composed / "ref" / "t" / "ref.binary").unlink()
    stage = open_stage(composed / "root.usda")
    m = get_material(stage, "/World/LooksB/from_reference")
    with pytest.raises(StageError) as exc:
        m.require_file()
    assert "/World/LooksB/from_reference" in str(exc.value)
    assert "t/ref.binary" in str(exc.value)
    result = ops.validate_stage(composed / "root.usda")
    assert not result["ok"]
    assert result["materials"]["/World/LooksA/from_sublayer"] != []  # no fit yet
    assert "t/ref.binary" in result["materials"]["/World/LooksB/from_reference"][0]


def test_missing_stage_names_path(tmp_path):
    with pytest.raises(StageError, match=str(tmp_path / "nope.usda")):
        ops.fit_stage(tmp_path / "nope.usda")


def test_broken_stage_names_path(tmp_path):
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\ndef Xform \"A\" {\n")
    with pytest.raises(StageError, match=r"bad\.usda"):
        open_stage(bad)


def test_unknown_prim_lists_measured_materials(composed):
    stage = open_stage(composed / "root.usda")
    with pytest.raises(PrimNotFoundError) as exc:
        get_material(stage, "/World/Looks/gold")
    msg = str(exc.value)
    assert "/World/Looks/gold" in msg
    for path in ("/World/LooksA/from_sublayer", "/World/LooksB/from_reference",
                 "/World/LooksC/from_payload"):
        assert path in msg
    with pytest.raises(PrimNotFoundError, match="from_payload"):
        ops.edit_stage(composed / "root.usda", "/World/Nope", sets={"roughness": 0.2})


def test_stage_without_measured_materials(tmp_path):
    from pxr import Usd

    stage = Usd.Stage.CreateNew(str(tmp_path / "empty.usda"))
    stage.DefinePrim("/World")
    stage.GetRootLayer().Save()
    with pytest.raises(StageError, match="MeasuredBrdfAPI"):
        ops.describe_stage(tmp_path / "empty.usda")
