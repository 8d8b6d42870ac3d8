"""``usdbrdf preview`` on measured files and stages, in-process and as a subprocess."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from brdf_usd.cli import main
from brdf_usd.render import images


@pytest.fixture(scope="module")
def table_file(tmp_path_factory, analytic_table):
    path = tmp_path_factory.mktemp("cli") / "ripple.binary"
    analytic_table.save(path)
    return path


def test_preview_file(gl, table_file, tmp_path, capsys):
    out = tmp_path / "p.png"
    assert main(["preview", str(table_file), "-o", str(out), "--size", "32",
                 "--exposure", "1"]) == 0
    assert capsys.readouterr().out.split() == [str(out), str(tmp_path / "p.preview.exr")]
    px, attrs = images.read_image(out.with_name(out.stem + ".preview.exr"))
    assert px.shape == (32, 32, 4) and attrs["brdf_usd:shade"] == "measured"
    assert attrs["brdf_usd:material"] == "ripple"
    assert float(images.read_image(out)[1]["brdf_usd:exposure"]) == 1.0


def test_preview_sheet_with_edit(gl, table_file, tmp_path):
    out = tmp_path / "s.png"
    assert main(["preview", str(table_file), "-o", str(out), "--size", "24", "--sheet",
                 "--set", "roughness=0.2", "--json"]) == 0
    for p in (out, out.with_name(out.stem + ".preview.exr"), tmp_path / "s_slices.png"):
        assert p.is_file()


def test_preview_sheet_residual_and_transfer(gl, table_file, tmp_path):
    out = tmp_path / "s.png"
    assert main(["preview", str(table_file), "-o", str(out), "--size", "24", "--sheet",
                 "--set", "roughness=0.2", "--transfer", "additive", "--residual", "fit"]) == 0
    _, attrs = images.read_image(out.with_name(out.stem + ".preview.exr"))
    assert "|fit residual|" in str(attrs) and "additive" in str(attrs)


def test_preview_env(gl, table_file, tmp_path):
    env = tmp_path / "env.exr"
    images.write_exr(env, np.ones((16, 32, 3), np.float32))
    out = tmp_path / "e.png"
    assert main(["preview", str(table_file), "-o", str(out), "--size", "16", "--env", str(env),
                 "--env-samples", "64"]) == 0
    px, _ = images.read_image(out.with_name(out.stem + ".preview.exr"))
    assert np.all(px[px[..., 3] > 0, :3] > 0)


def test_default_is_the_studio_and_rig_is_an_option(gl, table_file, tmp_path):
    from brdf_usd.cli import preview
    from brdf_usd.render import environment
    from brdf_usd.render.previews import Renderer, Shading, default_scene
    from brdf_usd.render.scene import Scene

    assert preview.DEFAULT_SAMPLES == environment.DEFAULT_SAMPLES
    table = Shading("measured", measured=__import__("brdf_usd").load(table_file))
    for args, scene in (([], default_scene()), (["--lights", "rig"], Scene())):
        out = tmp_path / f"d{len(args)}.png"
        assert main(["preview", str(table_file), "-o", str(out), "--size", "16", *args]) == 0
        px, _ = images.read_image(out.with_name(out.stem + ".preview.exr"))
        with Renderer(16, scene=scene) as r:
            np.testing.assert_allclose(px, r.render(table), rtol=1e-6, atol=1e-7)


def _cli(args, tmp_path):
    return subprocess.run([sys.executable, "-c", "import sys; from brdf_usd.cli import main; "
                           "sys.exit(main(sys.argv[1:]))", "preview", *args, "-o",
                           str(tmp_path / "o.png"), "--size", "8"],
                          capture_output=True, text=True, timeout=120)


def test_an_env_that_is_not_an_image_is_one_line(gl, table_file, tmp_path):
    """A text file named .exr, a truncated EXR and a folder: one stderr line, exit 2, no file."""
    text = tmp_path / "env.exr"
    text.write_text("not an image\n")
    good = tmp_path / "good.exr"
    images.write_exr(good, np.random.default_rng(0).uniform(0, 1, (64, 128, 3)).astype(
        np.float32))
    truncated = tmp_path / "truncated.exr"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    folder = tmp_path / "folder.hdr"
    folder.mkdir()
    for env, needle in ((text, "env.exr: cannot read"), (truncated, "truncated.exr: cannot"),
                        (folder, "folder.hdr: is a folder")):
        r = _cli([str(table_file), "--env", str(env)], tmp_path)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], r.stderr
        assert not (tmp_path / "o.png").exists() and not (tmp_path / "o.preview.exr").exists()


def test_bad_input_is_one_line(gl, table_file, tmp_path):
    for args, needle in (
        ([str(tmp_path / "none.binary")], "none.binary"),
        ([str(table_file), "--env", str(tmp_path / "x.png")], "valid extensions"),
        ([str(table_file), "--model", "phong", "--sheet"], "valid models"),
        ([str(table_file), "--set", "roughness=0.2", "--transfer", "scale"], "valid transfers"),
    ):
        r = subprocess.run([sys.executable, "-c", "import sys; from brdf_usd.cli import main; "
                            "sys.exit(main(sys.argv[1:]))", "preview", *args, "-o",
                            str(tmp_path / "o.png"), "--size", "8"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], r.stderr


def test_preview_stage(gl, tmp_path, analytic_table):
    """A stage's measured materials: their fit and edit from the stage."""
    build = pytest.importorskip("brdf_usd.usd.build")
    table = tmp_path / "ripple.binary"
    analytic_table.save(table)
    stage = build.build_demo_asset(tmp_path / "asset", {"ripple": table, "other": table})
    out = tmp_path / "looks.png"
    assert main(["preview", str(stage), "-o", str(out), "--size", "16", "--sheet"]) == 0
    _, attrs = images.read_image(out.with_name(out.stem + ".preview.exr"))
    assert len(eval(attrs["brdf_usd:materials"])) == 2  # JSON list of two prim paths
    out1 = tmp_path / "one.png"
    prims = eval(attrs["brdf_usd:materials"])
    assert main(["preview", str(stage), "-o", str(out1), "--size", "16", "--material",
                 prims[0]]) == 0
    assert out1.is_file()


def test_the_master_has_a_name_of_its_own_and_no_output_is_an_input(gl, table_file, tmp_path,
                                                                     capsys):
    """A reference ``gold.exr`` beside ``gold.png`` survives a preview; -o naming an input
    (the table itself, the environment map) is one line, exit 2, nothing written."""
    reference = tmp_path / "p.exr"
    reference.write_bytes(b"a Mitsuba reference")
    out = tmp_path / "p.png"
    assert main(["preview", str(table_file), "-o", str(out), "--size", "8",
                 "--lights", "rig"]) == 0
    assert capsys.readouterr().out.split() == [str(out), str(tmp_path / "p.preview.exr")]
    assert reference.read_bytes() == b"a Mitsuba reference"
    env = tmp_path / "map.preview.exr"
    images.write_exr(env, np.ones((8, 16, 3), np.float32))
    before = env.read_bytes()
    r = subprocess.run([sys.executable, "-c", "import sys; from brdf_usd.cli import main; "
                        "sys.exit(main(sys.argv[1:]))", "preview", str(table_file), "--size",
                        "8", "-o", str(tmp_path / "map.png"), "--env", str(env)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "is the input file" in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1
    assert env.read_bytes() == before and not (tmp_path / "map.png").exists()
