"""Every command that writes refuses an output that is one of its inputs (the same path, a
link to it, a hard link of it), before it reads anything: the input is never replaced."""

from __future__ import annotations

import os

import pytest

from tests.usd.assets import GOLD

from .conftest import one_error_line


@pytest.fixture
def source(tmp_path):
    from brdf_usd.measured.synthetic import synthetic_merl

    table, _ = synthetic_merl(seed=3, preset="gold")
    return table.save(tmp_path / "o.binary")


def _alias(source, how: str):
    """The output path: the source itself, a symbolic link to it, or a hard link of it."""
    if how == "same":
        return source
    alias = source.with_name(f"alias_{how}.json")
    (alias.symlink_to if how == "symlink" else lambda t: os.link(t, alias))(source)
    return alias


COMMANDS = {
    "fit": lambda src, out: ("fit", src, "-o", out),
    "edit": lambda src, out: ("edit", src, "--set", "roughness=0.1", "-o", out),
    "convert": lambda src, out: ("convert", src, out.with_suffix(".binary")
                                 if out == src else out),
    "interpolate": lambda src, out: ("interpolate", src, src, "-o", out),
    "preview": lambda src, out: ("preview", src, "-o", out),
    "render": lambda src, out: ("render", src, "-o", out),
}


@pytest.mark.parametrize("how", ["same", "symlink", "hardlink"])
@pytest.mark.parametrize("command", COMMANDS)
def test_an_output_that_is_the_input_is_refused(cli, source, command, how):
    before = source.read_bytes()
    out = _alias(source, how)
    if command in ("convert", "render") and how != "same":
        out = out.rename(out.with_suffix(".binary" if command == "convert" else ".exr"))
    if command == "render" and how == "same":
        out = source.rename(source.with_suffix(".exr"))
        source = out
    line = one_error_line(*cli(*COMMANDS[command](source, out))[::2])
    assert "is the input file" in line, line
    assert source.read_bytes() == before


def test_preview_of_a_stage_refuses_to_overwrite_its_layer(cli, asset):
    layer = asset.parent / "asset" / "looks.usda"
    before = layer.read_bytes()
    image = asset.parent / "looks.png"
    image.symlink_to(layer)
    line = one_error_line(*cli("preview", asset, "--material", GOLD, "-o", image)[::2])
    assert "is the input file" in line and "looks.usda" in line
    assert layer.read_bytes() == before


def test_an_edit_fit_file_is_not_the_output(cli, source, tmp_path):
    fit = tmp_path / "fit.json"
    code, _, err = cli("fit", source, "-o", fit)
    assert code == 0, err
    before = fit.read_bytes()
    line = one_error_line(*cli("edit", source, "--fit", fit, "--set", "roughness=0.1",
                               "-o", fit)[::2])
    assert "is the input file" in line and fit.read_bytes() == before
