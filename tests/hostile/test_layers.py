"""Every layer of a stage is checked before USD opens it: a FIFO, a device, a file that is no
layer, as the edits layer or as one of its sublayers, is one line naming it, never a hang."""

from __future__ import annotations

import os

import pytest

from tests.usd.assets import GOLD, tree, usdbrdf

from .conftest import one_error_line

COMMANDS = {
    "inspect": ("inspect",),
    "validate": ("validate",),
    "fit": ("fit", "--force"),
    "edit": ("edit", "--material", GOLD, "--set", "roughness=0.2"),
    "publish": ("publish",),
}


def _add_sublayer(edits, name: str) -> None:
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(edits))
    layer.subLayerPaths.insert(0, f"./{name}")
    assert layer.Save()


def _one_line(proc) -> str:
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("usdbrdf: error: ") and "Traceback" not in proc.stderr
    return lines[0]


@pytest.mark.parametrize("command", COMMANDS)
def test_a_fifo_as_the_edits_layer_does_not_hang(asset, command):
    edits = asset.with_name("shot.edits.usda")
    edits.unlink()
    os.mkfifo(edits)
    before = tree(asset.parent)
    line = _one_line(usdbrdf(*COMMANDS[command][:1], str(asset), *COMMANDS[command][1:],
                             timeout=60))
    assert "FIFO" in line and str(edits) in line
    assert tree(asset.parent) == before


@pytest.mark.parametrize("command", ["validate", "fit", "publish"])
def test_a_fifo_sublayer_of_the_edits_layer_does_not_hang(asset, command):
    _add_sublayer(asset.with_name("shot.edits.usda"), "more.usda")
    os.mkfifo(asset.with_name("more.usda"))
    line = _one_line(usdbrdf(*COMMANDS[command][:1], str(asset), *COMMANDS[command][1:],
                             timeout=60))
    assert "FIFO" in line and "more.usda" in line


@pytest.mark.parametrize("target, name, says", [
    ("/dev/zero", "zero.usda", "character device"),
    ("/dev/urandom", "noise.usdc", "character device"),
    ("/etc/passwd", "passwd.usda", "cannot be read"),
])
def test_a_bad_sublayer_stops_publish_before_anything_is_written(cli, asset, target, name,
                                                                 says):
    if not os.path.exists(target):
        pytest.skip(f"{target} does not exist on this system")
    _add_sublayer(asset.with_name("shot.edits.usda"), name)
    asset.with_name(name).symlink_to(target)
    before = tree(asset.parent)
    line = one_error_line(*cli("publish", asset)[::2])
    assert says in line and name in line
    assert tree(asset.parent) == before
    assert not (asset.parent / "published").exists()


def test_an_oversized_layer_is_refused_unread(cli, asset):
    from brdf_usd.usd.stage import MAX_LAYER_BYTES

    big = asset.with_name("big.usda")
    with open(big, "wb") as f:  # sparse: nothing of it is on disk
        f.write(b"#usda 1.0\n")
        f.truncate(MAX_LAYER_BYTES + 1)
    _add_sublayer(asset.with_name("shot.edits.usda"), "big.usda")
    line = one_error_line(*cli("inspect", asset)[::2])
    assert "big.usda" in line and str(MAX_LAYER_BYTES) in line


def test_a_fifo_as_a_referenced_layer_is_refused(cli, asset):
    looks = asset.parent / "asset" / "looks.usda"
    looks.unlink()
    os.mkfifo(looks)
    line = one_error_line(*cli("inspect", asset)[::2])
    assert "FIFO" in line and "looks.usda" in line
