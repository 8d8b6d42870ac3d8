"""``-v``/``-q``: log records of the ``brdf_usd`` loggers on stderr, progress bars off with
``-q``; stdout keeps the commands' results (pure JSON with ``--json``)."""

from __future__ import annotations

import json
import logging
import subprocess
import sys

import pytest

from brdf_usd import _progress
from brdf_usd.cli import main
from brdf_usd.measured.synthetic import synthetic_merl

CLI = "import sys; from brdf_usd.cli import main; sys.exit(main(sys.argv[1:]))"


def usdbrdf(*args):
    return subprocess.run([sys.executable, "-c", CLI, *map(str, args)], capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def merl(tmp_path_factory):
    table, _ = synthetic_merl(seed=1, preset="gold")
    return table.save(tmp_path_factory.mktemp("logging") / "gold.binary")


@pytest.fixture
def stage(tmp_path, merl):
    pytest.importorskip("pxr", reason="the stage commands need the 'usd' extra")
    from brdf_usd.usd.build import build_demo_asset

    return build_demo_asset(tmp_path / "asset", {"gold": merl})


@pytest.fixture
def bars_on(monkeypatch):
    """Progress bars forced on (stderr is no terminal under pytest) and shown at once (not
    after :data:`brdf_usd._progress.DELAY`: these steps are quick here), restored afterwards."""
    saved = _progress._enabled
    monkeypatch.setattr(_progress, "DELAY", 0.0)
    _progress.set_enabled(True)
    yield
    _progress.set_enabled(saved)


def test_verbose_logs_info_on_stderr_and_json_stays_pure(merl):
    result = usdbrdf("-v", "fit", merl, "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["model"] == "ggx"  # stdout: the JSON and nothing else
    lines = result.stderr.splitlines()
    assert lines and all(line.startswith("usdbrdf: info: ") for line in lines), lines
    assert f"usdbrdf: info: read {merl} (merl)" in lines
    assert any(line.startswith(f"usdbrdf: info: fitted ggx (log metric) to {merl} in ")
               for line in lines), lines


def test_default_and_quiet_print_no_info(merl):
    for flags in ((), ("-q",), ("-v",)):
        result = usdbrdf(*flags, "inspect", merl)
        assert result.returncode == 0, result.stderr
        assert "merl measured BRDF" in result.stdout  # the command's own result stays
        info = f"usdbrdf: info: read {merl} (merl)\n"
        assert result.stderr == (info if flags == ("-v",) else "")


def test_very_verbose_adds_debug_with_the_traceback_before_the_one_error_line(tmp_path):
    missing = tmp_path / "nope.binary"
    result = usdbrdf("-vv", "inspect", missing)
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert lines[0] == "usdbrdf: debug [brdf_usd.cli]: the error's traceback (-vv)"
    assert "Traceback (most recent call last):" in result.stderr
    assert lines[-1] == f"usdbrdf: error: {missing}: no such file"
    plain = usdbrdf("inspect", missing)  # without -vv: the one line, unchanged
    assert plain.returncode == 2 and plain.stderr == f"usdbrdf: error: {missing}: no such file\n"


def test_quiet_and_verbose_exclude_each_other(capsys, merl):
    assert main(["-q", "-v", "inspect", str(merl)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.startswith("usdbrdf: error: -q/--quiet and -v/--verbose exclude each other")


def test_stage_fit_shows_a_bar_over_materials_and_quiet_turns_it_off(capsys, stage, bars_on):
    assert main(["fit", str(stage)]) == 0
    out, err = capsys.readouterr()
    assert "/World/Looks/gold: ggx fitted" in out
    assert "fitting materials" in err and "1/1" in err  # tqdm's bar on stderr
    assert main(["-q", "fit", str(stage), "--force", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)[0]["reused"] is False
    assert err == ""
    assert _progress._enabled is True  # -q lasts one run of main()


def test_main_leaves_the_package_logger_as_it_found_it(capsys, merl):
    logger = logging.getLogger("brdf_usd")
    before = logger.level, list(logger.handlers)
    assert main(["-vv", "inspect", str(merl)]) == 0
    assert "usdbrdf: info [brdf_usd.measured]: read" in capsys.readouterr().err
    assert (logger.level, list(logger.handlers)) == before
    assert any(isinstance(h, logging.NullHandler) for h in logger.handlers)


def test_publish_shows_bars_over_its_long_steps(capsys, stage, bars_on):
    assert main(["fit", str(stage)]) == 0
    assert main(["edit", str(stage), "--material", "/World/Looks/gold", "--set",
                 "roughness=0.2"]) == 0
    capsys.readouterr()
    assert main(["publish", str(stage), "--no-previews"]) == 0
    out, err = capsys.readouterr()
    assert "new version v001" in out
    assert "validating" in err and "publishing tables" in err and "1/1" in err
    assert main(["-q", "publish", str(stage), "--no-previews"]) == 0
    assert capsys.readouterr().err == ""
