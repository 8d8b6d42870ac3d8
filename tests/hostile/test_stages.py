"""Hostile stages: planted links, wrong-typed attributes, corrupt or read-only edits layers,
wrong tokens, flipped published bytes, USD's own warnings."""

from __future__ import annotations

import os
import stat

import pytest

from tests.usd.assets import GOLD, tree

from .conftest import one_error_line


def _edits(stage):
    return stage.with_name("shot.edits.usda")


def _author(layer_path, prim, name, type_name, value):
    """Author ``name`` on ``prim`` in a layer with Sdf (replacing any spec of another type)."""
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(layer_path))
    spec = layer.GetPrimAtPath(prim) or Sdf.CreatePrimInLayer(layer, prim)
    old = spec.attributes.get(name)
    if old is not None:
        spec.RemoveProperty(old)
    Sdf.AttributeSpec(spec, name, getattr(Sdf.ValueTypeNames, type_name)).default = value
    assert layer.Save()


def test_a_lock_link_is_refused_and_its_target_kept(cli, asset, tmp_path):
    precious = tmp_path / "precious"
    precious.write_text("do not truncate me")
    lock = asset.with_name(".shot.usdbrdf.lock")
    lock.unlink(missing_ok=True)  # the copied asset's own lock
    lock.symlink_to(precious)
    line = one_error_line(*cli("fit", asset, "--force")[::2])
    assert "symbolic link" in line and str(lock) in line
    assert precious.read_text() == "do not truncate me"


def test_a_lock_hard_link_is_refused(cli, asset, tmp_path):
    precious = asset.parent / "precious"
    precious.write_text("keep")
    asset.with_name(".shot.usdbrdf.lock").unlink(missing_ok=True)
    os.link(precious, asset.with_name(".shot.usdbrdf.lock"))
    line = one_error_line(*cli("publish", asset)[::2])
    assert "hard link" in line
    assert precious.read_text() == "keep"


def test_the_lock_is_not_truncated_between_runs(cli, asset):
    code, _, err = cli("fit", asset)
    assert code == 0, err
    lock = asset.with_name(".shot.usdbrdf.lock")
    assert lock.is_file() and not lock.is_symlink()


def test_an_edits_layer_linked_outside_the_folder_is_not_written(cli, asset, tmp_path):
    outside = tmp_path / "outside.usda"
    edits = _edits(asset)
    outside.write_bytes(edits.read_bytes())
    edits.unlink()
    edits.symlink_to(outside)
    before = outside.read_bytes()
    line = one_error_line(*cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")[::2])
    assert "outside the stage's folder" in line
    assert outside.read_bytes() == before


WRONG = [
    ("brdf:measured:file", "String", "gold.binary", "string"),
    ("brdf:measured:file", "Int", 3, "int"),
    ("brdf:measured:file", "AssetArray", ["./tables/gold.binary"], "asset[]"),
    ("brdf:fit:ggx:roughness", "String", "0.3", "string"),
    ("brdf:edit:roughness", "String", "0.1", "string"),
    ("brdf:edit:roughness", "Double3", (1.0, 2.0, 3.0), "double3"),
]


@pytest.mark.parametrize("name, type_name, value, shown", WRONG,
                         ids=[f"{n}-{t}" for n, t, _, _ in WRONG])
def test_wrong_typed_attributes_give_one_line(cli, asset, name, type_name, value, shown):
    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code == 0, err
    edits = _edits(asset)
    _author(edits, GOLD, name, type_name, value)
    before = tree(asset.parent)
    commands = [("inspect",), ("validate",), ("publish",), ("edit", "--material", GOLD,
                                                          "--set", "roughness=0.25")]
    if not name.startswith("brdf:edit:"):
        commands.append(("fit", "--force"))  # a fit does not read the edit's deltas
    for cmd in commands:
        line = one_error_line(*cli(cmd[0], asset, *cmd[1:])[::2])
        assert GOLD in line and name in line and str(edits) in line and shown in line, line
    assert tree(asset.parent) == before  # nothing written


@pytest.mark.parametrize("content", [b"x\n", b"", b"#usda 1.0\n(\n garbage {{{"])
def test_a_corrupt_edits_layer_gives_one_line(cli, asset, content):
    edits = _edits(asset)
    edits.write_bytes(content)
    before = tree(asset.parent)
    for cmd in ("inspect", "validate", "fit", "publish"):
        line = one_error_line(*cli(cmd, asset)[::2])
        assert "shot.edits.usda" in line and "cannot be read" in line
    assert tree(asset.parent) == before


def test_a_root_layer_with_a_syntax_error_names_where(cli, tmp_path):
    """USD's parser message (which spans lines) reaches the one error line, with the line and
    column; the root layer has no entry that uses it, so the advice is to repair it."""
    stage = tmp_path / "broken.usda"
    stage.write_text('#usda 1.0\ndef Material "m" (\n    prepend apiSchemas = ["X"]) {\n'
                     '    token a = "b" }\n')
    before = tree(tmp_path)
    for cmd in ("inspect", "validate", "fit"):
        line = one_error_line(*cli(cmd, stage)[::2])
        assert f"{stage}: stage: cannot be read (" in line, line
        assert "broken.usda:4:" in line and "Expected }" in line, line  # where, and what
        assert line.endswith("; repair it"), line
    assert tree(tmp_path) == before


def test_a_read_only_edits_layer_stops_publish_before_any_table(cli, asset):
    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code == 0, err
    edits = _edits(asset)
    edits.chmod(stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
    before = tree(asset.parent)
    for cmd in (("publish",), ("fit", "--force"),
                ("edit", "--material", GOLD, "--set", "roughness=0.3")):
        line = one_error_line(*cli(cmd[0], asset, *cmd[1:])[::2])
        assert "read-only" in line and str(edits) in line
    assert tree(asset.parent) == before
    assert not (asset.parent / "published").exists()


def test_a_failed_fit_leaves_the_root_layer(cli, asset):
    edits = _edits(asset)
    edits.unlink()
    from pxr import Sdf

    root = Sdf.Layer.FindOrOpen(str(asset))
    del root.subLayerPaths[:]
    assert root.Save()
    table = asset.parent / "asset" / "tables" / "gold.binary"
    table.unlink()
    table.write_bytes(b"\x5a\x00\x00\x00" * 3 + b"short")
    root_before = asset.read_bytes()
    line = one_error_line(*cli("fit", asset)[::2])
    assert "gold.binary" in line
    assert asset.read_bytes() == root_before
    assert not edits.exists()


def test_publish_checks_format_and_blend_mode_tokens(cli, asset):
    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code == 0, err
    edits = _edits(asset)
    _author(edits, GOLD, "brdf:measured:format", "Token", "exr")
    line = one_error_line(*cli("publish", asset)[::2])
    assert "brdf:measured:format" in line and "'exr'" in line and "'merl'" in line
    _author(edits, GOLD, "brdf:measured:format", "Token", "rgl")
    line = one_error_line(*cli("publish", asset)[::2])
    assert "'rgl'" in line and "a 'merl' file" in line
    _author(edits, GOLD, "brdf:measured:format", "Token", "merl")
    _author(edits, GOLD, "brdf:edit:blendMode", "Token", "weird")
    line = one_error_line(*cli("publish", asset)[::2])
    assert "brdf:edit:blendMode" in line and "'weird'" in line and "'auto'" in line
    assert not (asset.parent / "published").exists()


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_a_flipped_published_byte_is_found_and_repaired(cli, asset):
    from brdf_usd.files import sha256_file

    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code == 0, err
    code, _, err = cli("publish", asset)
    assert code == 0, err
    code, out, _ = cli("validate", asset)
    assert code == 0, out
    table = next((asset.parent / "published" / "v001").glob("gold.*.binary"))
    good = sha256_file(table)
    table.chmod(0o644)  # finished versions are read-only: the damage is deliberate
    with open(table, "r+b") as f:
        f.seek(1000)
        b = f.read(1)
        f.seek(1000)
        f.write(bytes([b[0] ^ 0x01]))
    code, out, _ = cli("validate", asset)
    assert code == 1 and "gold" in out and "brdf:published:sha256" in out
    code, _, err = cli("publish", asset)
    assert code == 0, err
    # the damaged version is left as it is; the repair is a new version the stage points at
    repaired = asset.parent / "published" / "v002" / table.name
    assert sha256_file(repaired) == good
    assert cli("validate", asset)[0] == 0


def test_usd_warnings_never_print_above_the_error_line(cli, asset):
    # a sublayer that does not exist: USD warns while opening the stage
    from pxr import Sdf

    root = Sdf.Layer.FindOrOpen(str(asset))
    root.subLayerPaths.append("./missing_layer.usda")
    assert root.Save()
    line = one_error_line(*cli("edit", asset, "--material", "/World/nope", "--set", "x=1")[::2])
    assert line.startswith("usdbrdf: error: ") and "missing_layer" in line
    code, _, err = cli("inspect", asset)
    assert code == 0
    assert all(ln.startswith("usdbrdf: warning: USD: ") for ln in err.strip().splitlines()), err


def test_unknown_transfers_are_one_line_and_write_nothing(cli, asset, tmp_path):
    """An unknown --transfer (file and stage) and an unknown brdf:edit:transfer token on the
    stage: one line naming it and the valid ones, exit 2, nothing written."""
    table = asset.parent / "asset" / "tables" / "gold.binary"
    out = tmp_path / "out.binary"
    line = one_error_line(*cli("edit", table, "--set", "roughness=0.2", "--transfer",
                               "multiply", "-o", out)[::2])
    assert "'multiply'" in line and "'additive', 'ratio' or 'auto'" in line
    assert not out.exists()
    edits = _edits(asset)
    before = edits.read_bytes() if edits.exists() else None
    line = one_error_line(*cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2",
                               "--transfer", "multiply")[::2])
    assert "'multiply'" in line
    assert (edits.read_bytes() if edits.exists() else None) == before
    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code == 0, err
    _author(edits, GOLD, "brdf:edit:transfer", "Token", "multiply")
    line = one_error_line(*cli("publish", asset)[::2])
    assert "brdf:edit:transfer" in line and "'multiply'" in line and "'auto'" in line
    assert "shot.edits.usda" in line  # the layer that authored it
    assert not (asset.parent / "published").exists()
