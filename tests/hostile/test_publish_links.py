"""The edits layer re-made once when deleted; what sits at a version's name, a root layer and a
``published/`` that are links: one line each, nothing written through them."""

from __future__ import annotations

from tests.usd.assets import GOLD, tree

from .conftest import one_error_line


def test_a_deleted_edits_layer_is_made_again_once(cli, asset):
    edits = asset.with_name("shot.edits.usda")
    root_before = asset.read_text()
    edits.unlink()
    code, _, err = cli("fit", asset)
    assert code == 0 and "Traceback" not in err, err
    assert asset.read_text() == root_before  # still one subLayers entry, nothing else changed
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(asset))
    assert list(layer.subLayerPaths).count("./shot.edits.usda") == 1
    code, out, err = cli("inspect", asset, "--json")
    assert code == 0, err
    assert '"ggx"' in out and str(edits) in out  # the fits are in the new edits layer
    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code in (0, 1) and "Traceback" not in err, err


def test_a_dangling_link_at_the_next_version_name_is_one_line(cli, asset):
    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code in (0, 1), err
    published = asset.parent / "published"
    published.mkdir()
    (published / "v001").symlink_to("/nonexistent/usdbrdf")
    line = one_error_line(*cli("publish", asset, "--no-previews")[::2])
    assert "v001" in line and "not a version folder" in line
    assert sorted(p.name for p in published.iterdir()) == ["v001"]


def test_a_root_layer_linked_outside_its_folder_is_not_written(cli, asset, tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    real = outside / "shot.usda"
    real.write_bytes(asset.read_bytes())
    asset.with_name("shot.edits.usda").unlink()  # the fit must sublayer a new edits layer
    asset.unlink()
    asset.symlink_to(real)
    before = real.read_bytes()
    line = one_error_line(*cli("fit", asset)[::2])
    assert "root layer" in line and "outside the stage's folder" in line
    assert real.read_bytes() == before and not (outside / "shot.edits.usda").exists()


def test_a_root_layer_linked_inside_its_folder_is_followed(cli, asset):
    real = asset.with_name("shot_v2.usda")
    asset.rename(real)
    asset.symlink_to(real.name)
    code, _, err = cli("fit", asset)
    assert code == 0, err


def test_published_linked_to_another_folder_receives_nothing(cli, asset, tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (asset.parent / "published").symlink_to(elsewhere)
    line = one_error_line(*cli("publish", asset, "--no-previews")[::2])
    assert "published" in line and "outside the stage's folder" in line
    assert list(elsewhere.iterdir()) == []


def test_an_explicit_out_may_be_anywhere(cli, asset, tmp_path):
    out = tmp_path / "show" / "pub"
    code, _, err = cli("publish", asset, "--out", out, "--no-previews")
    assert code == 0, err
    assert (out / "v001" / "publish.usda").is_file()
    assert tree(out)
