"""Publish integrity: a layer that fails while a version is integrated leaves the stage on the
previous version and no new version behind; reuse of a published file checks its content."""

from __future__ import annotations

import os

import pytest

from tests.usd.assets import GOLD

from .conftest import one_error_line


def _pointer(asset) -> list[str]:
    from pxr import Sdf

    layer = Sdf.Layer.OpenAsAnonymous(str(asset.with_name("shot.edits.usda")))
    return [p for p in layer.subLayerPaths if "publish.usda" in p]


def test_a_layer_that_breaks_during_integration_leaves_the_previous_version(cli, asset):
    """The publish stages run as Pyblish runs them; between extract and integrate (another
    process, a network share), the edits layer gains a sublayer that is not a layer."""
    from brdf_usd.errors import StageError
    from brdf_usd.usd import author as A
    from brdf_usd.usd.publish import collect, discard, extract, integrate, plan, validate

    code, _, err = cli("publish", asset, "--no-previews")
    assert code == 0, err
    pointer = _pointer(asset)
    assert pointer and pointer[0].endswith("v001/publish.usda")
    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code in (0, 1), err

    ctx = collect(asset, None, with_previews=False)
    validate(ctx)
    assert plan(ctx)
    extract(ctx)
    bad = asset.with_name("passwd.usda")
    bad.write_text("root:x:0:0:root:/root:/bin/bash\n")
    layer = A.find_edits_layer(ctx.stage)
    layer.subLayerPaths.insert(0, "./passwd.usda")
    with pytest.raises(StageError, match="cannot be read"):
        try:  # as publish() and the Pyblish integrator run it
            integrate(ctx)
        except BaseException:
            discard(ctx)
            raise
    published = asset.parent / "published"
    assert sorted(p.name for p in published.iterdir() if not p.name.startswith(".")) == ["v001"]
    assert not [p for p in published.iterdir() if p.name.endswith(".staging")]
    assert _pointer(asset) == pointer  # still the previous version


def test_a_bad_sublayer_planted_before_publish_is_refused_before_any_version(cli, asset):
    from pxr import Sdf

    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code in (0, 1), err
    layer = Sdf.Layer.FindOrOpen(str(asset.with_name("shot.edits.usda")))
    layer.subLayerPaths.insert(0, "./zero.usda")
    assert layer.Save()
    asset.with_name("zero.usda").symlink_to(os.devnull)
    line = one_error_line(*cli("publish", asset, "--no-previews")[::2])
    assert "zero.usda" in line
    assert not (asset.parent / "published").exists()


def test_a_byte_changed_with_its_mtime_restored_is_not_reused(cli, asset):
    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code in (0, 1), err
    code, _, err = cli("publish", asset, "--no-previews")
    assert code == 0, err
    v001 = asset.parent / "published" / "v001"
    table = next(v001.glob("gold.*.binary"))
    st = table.stat()
    os.chmod(v001, 0o755)
    os.chmod(table, 0o644)
    with open(table, "r+b") as f:  # one bit of one value, size kept
        f.seek(4096)
        byte = f.read(1)
        f.seek(4096)
        f.write(bytes([byte[0] ^ 1]))
    os.utime(table, ns=(st.st_atime_ns, st.st_mtime_ns))
    os.chmod(table, 0o444)
    os.chmod(v001, 0o555)
    assert table.stat().st_mtime_ns == st.st_mtime_ns and table.stat().st_size == st.st_size
    code, out, err = cli("publish", asset, "--list")
    assert "content changed" in out + err
    code, out, err = cli("publish", asset, "--no-previews", "--json")
    assert code == 0, err
    import json

    report = json.loads(out)
    assert report["new_version"] and report["version"] == "v002"
    assert _pointer(asset)[0].endswith("v002/publish.usda")
