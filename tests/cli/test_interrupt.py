"""``usdbrdf`` alone prints the usage; Ctrl-C anywhere is one line, exit 130, no traceback and
nothing half-written. Real subprocesses, interrupted as a terminal does: SIGINT to the whole
process group (the editor's render child included)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.usd.assets import ROOT, usdbrdf

CODE = "import sys; from brdf_usd.cli import run; sys.argv[0] = 'usdbrdf'; run()"


def _start(*args: str, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-c", CODE, *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True,  # its own process group, as in a terminal
                            preexec_fn=_default_sigint)


def _default_sigint() -> None:
    """SIGINT as a terminal gives it: a test run started in the background (``cmd &``) has it
    ignored, which its children inherit, and Python then installs no Ctrl-C handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _wait_for(stream, words: str, timeout: float = 120.0) -> str:
    """Read lines of ``stream`` until one holds ``words``; what was read."""
    seen, end = "", time.monotonic() + timeout
    while time.monotonic() < end:
        line = stream.readline()
        if not line:
            break
        seen += line
        if words in line:
            return seen
    raise AssertionError(f"{words!r} never printed; got {seen!r}")


def _interrupt(proc: subprocess.Popen) -> tuple[int, str, str]:
    os.killpg(proc.pid, signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode, out, err


def _one_line(err: str, seen: str = "") -> None:
    said = [ln for ln in (seen + err).splitlines() if ln.strip() and "info:" not in ln]
    assert said == ["usdbrdf: interrupted"], err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err


@pytest.mark.parametrize("args", [(), ("db",)])
def test_no_arguments_prints_the_usage_exit_0(args):
    r = usdbrdf(*args, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("Usage: usdbrdf") and "Commands:" in r.stdout
    assert r.stderr == "" and "\\n" not in r.stdout


def test_ctrl_c_in_a_file_edit_exits_130_and_writes_nothing(tmp_path):
    from brdf_usd.measured.synthetic import synthetic_merl

    table, _ = synthetic_merl(seed=0, preset="gold")
    src = table.save(tmp_path / "gold.binary")
    before = src.read_bytes()
    proc = _start("-v", "edit", str(src), "--set", "roughness=0.2", "-o", "out.binary",
                  cwd=tmp_path)
    seen = _wait_for(proc.stderr, "usdbrdf: info: read")  # fitting now: seconds of work
    code, _, err = _interrupt(proc)
    assert code == 130, err
    _one_line(err, seen)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gold.binary"]  # no temp, no output
    assert src.read_bytes() == before


def test_ctrl_c_in_the_editor_exits_130_without_the_render_childs_traceback(asset):
    proc = _start("edit", str(asset), "--no-browser", cwd=asset.parent)
    _wait_for(proc.stdout, "usdbrdf editor: http://127.0.0.1:")
    time.sleep(3.0)  # the render child starts (imports, GL context) while the page would load
    edits = asset.parent / "shot.edits.usda"
    before = edits.read_bytes()
    code, _, err = _interrupt(proc)
    assert code == 130, err
    _one_line(err)
    assert edits.read_bytes() == before


def test_ctrl_c_in_a_publish_leaves_no_version_and_no_staging_folder(asset):
    from brdf_usd.usd import ops
    from brdf_usd.usd.versions import list_versions

    ops.edit_stage(asset, "/World/Looks/gold", "ggx", sets={"roughness": 0.2})
    edits = asset.parent / "shot.edits.usda"
    before = edits.read_bytes()
    proc = _start("-v", "publish", str(asset), cwd=asset.parent)
    seen = _wait_for(proc.stderr, ".staging/")  # tables written, previews and integrate next
    code, _, err = _interrupt(proc)
    assert code == 130, seen + err
    _one_line(err, seen)
    published = asset.parent / "published"
    assert not [p.name for p in published.iterdir() if "staging" in p.name or
                p.name.startswith("v0")]
    assert list_versions(published) == [] and edits.read_bytes() == before
