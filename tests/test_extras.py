"""The numeric core without the optional extras (USD, previews, editor, Pyblish), as inside a DCC
or after ``pip install brdf_usd`` alone: it imports, fits and edits; a command that needs an
extra says which one in one line, exit code 2.

Two real set-ups: a fresh interpreter of this venv in which importing ``pxr``, ``OpenImageIO``,
``moderngl``, ``glcontext``, ``MaterialX`` or ``pyblish`` raises ``ModuleNotFoundError`` (a
``sys.meta_path`` blocker), and a fresh venv holding the core's packages only.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
from importlib import metadata
from pathlib import Path

import pytest

from brdf_usd._extras import EXTRAS, MissingExtraError, missing_extra, require
from brdf_usd.errors import BrdfUsdError, RenderError
from brdf_usd.files import sha256_file
from brdf_usd.measured.synthetic import synthetic_merl

ROOT = Path(__file__).resolve().parent.parent
BLOCKED = ("pxr", "OpenImageIO", "moderngl", "glcontext", "MaterialX", "pyblish", "mitsuba",
           "drjit")
#: Run first in the child: the optional packages are "not installed".
PRELUDE = f"""
import importlib.abc, sys
class _NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in {BLOCKED!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
sys.meta_path.insert(0, _NotInstalled())
"""
CLI = PRELUDE + "from brdf_usd.cli import main; sys.exit(main(sys.argv[1:]))"
TRUTH = {"diffuse": (0.05, 0.03, 0.01), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}


def _python(code: str, *args, python: str = sys.executable, env=None, cwd=None):
    return subprocess.run([python, "-c", code, *map(str, args)], capture_output=True,
                          text=True, timeout=300, env=env, cwd=cwd)


@pytest.fixture(scope="module")
def merl(tmp_path_factory):
    table, _ = synthetic_merl(seed=1, **TRUTH)
    return table.save(tmp_path_factory.mktemp("extras") / "gold.binary")


@pytest.fixture
def stage(tmp_path, merl):
    """A real (minimal) stage file on disk: the command must fail before touching it."""
    path = tmp_path / "shot.usda"
    path.write_text(f'#usda 1.0\n\ndef Material "gold" (\n    prepend apiSchemas = '
                    f'["MeasuredBrdfAPI"]\n)\n{{\n    asset brdf:measured:file = @{merl}@\n}}\n')
    return path


def _the_extra_line(result, command: str, extra: str, module: str) -> None:
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr, result.stderr
    assert result.stderr.strip() == (
        f"usdbrdf: error: usdbrdf {command} needs the {extra!r} extra: "
        f"pip install 'brdf_usd[{extra}]' (No module named {module!r})")


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_the_core_imports_fits_and_edits_without_the_extras(merl):
    code = PRELUDE + f"""
import json
import numpy as np
import brdf_usd, brdf_usd.measured, brdf_usd.fit, brdf_usd.edit, brdf_usd.physics
import brdf_usd.models, brdf_usd.colour, brdf_usd.errors, brdf_usd.files
from brdf_usd.library import interpolate
m = brdf_usd.load({str(merl)!r})
f = brdf_usd.fit(m, model="ggx", metric="log")
e = brdf_usd.edit(m, f, {{"roughness": 0.2}})
n = np.array([0.0, 0.0, 1.0])
try:
    import pxr
    blocked = False
except ImportError:
    blocked = True
print(json.dumps({{
    "roughness": f.params["roughness"],
    "sharper": bool(np.all(e.evaluate(n, n) > m.evaluate(n, n))),
    "plausible": brdf_usd.physics.verdict(e).ok,
    "blocked": blocked,
    "loaded": sorted(k for k in sys.modules if k.partition(".")[0] in {BLOCKED!r}),
}}))
"""
    result = _python(code)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["blocked"] and data["loaded"] == []
    assert data["roughness"] == pytest.approx(TRUTH["roughness"], rel=0.1)
    assert data["sharper"] and data["plausible"]


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_the_file_commands_work_and_the_stage_and_preview_ones_name_their_extra(
        merl, stage, tmp_path):
    fitted = _python(CLI, "fit", merl, "--json")
    assert fitted.returncode == 0, fitted.stderr
    assert json.loads(fitted.stdout)["params"]["roughness"] == pytest.approx(0.3, rel=0.1)

    out = tmp_path / "sharper.binary"
    before = sha256_file(merl)
    edited = _python(CLI, "edit", merl, "--set", "roughness=0.2", "-o", out)
    assert edited.returncode == 0, edited.stderr
    assert out.is_file() and sha256_file(merl) == before

    stage_bytes = stage.read_bytes()
    _the_extra_line(_python(CLI, "preview", merl, "-o", tmp_path / "p.png"), "preview",
                    "preview", "moderngl")
    _the_extra_line(_python(CLI, "fit", stage), "fit", "usd", "pxr")
    _the_extra_line(_python(CLI, "edit", stage, "--set", "roughness=0.2"), "edit", "usd", "pxr")
    assert stage.read_bytes() == stage_bytes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sharper.binary", "shot.usda"]


def test_missing_extra_error_is_an_import_error_naming_the_extra(tmp_path, monkeypatch):
    assert require("json").dumps(1) == "1"
    with pytest.raises(MissingExtraError) as info:
        require("not_a_module_xyz.sub", extra="usd", what="brdf_usd.usd")
    exc = info.value
    assert isinstance(exc, ModuleNotFoundError) and isinstance(exc, BrdfUsdError)
    assert (exc.extra, exc.name) == ("usd", "not_a_module_xyz")
    assert str(exc) == ("brdf_usd.usd needs the 'usd' extra: pip install 'brdf_usd[usd]' "
                        "(No module named 'not_a_module_xyz')")
    # a module that is there but imports a missing one is not a missing extra of its own
    (tmp_path / "half_installed_xyz.py").write_text("import not_a_module_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError) as info:
        require("half_installed_xyz", extra="usd")
    assert not isinstance(info.value, MissingExtraError)
    assert info.value.name == "not_a_module_xyz"


def test_missing_extra_classifies_errors_by_module_and_by_cause():
    assert set(BLOCKED) == set(EXTRAS)
    found = missing_extra(ModuleNotFoundError("No module named 'pxr.Usd'", name="pxr.Usd"))
    assert (found.extra, found.module) == ("usd", "pxr")
    # an error raised while handling a failed import (``raise RenderError(...) from None``)
    try:
        try:
            raise ModuleNotFoundError("No module named 'moderngl'", name="moderngl")
        except ImportError:
            raise RenderError("moderngl is not installed") from None
    except RenderError as exc:
        assert missing_extra(exc, "usdbrdf preview").extra == "preview"
    assert missing_extra(ModuleNotFoundError("No module named 'foo'", name="foo")) is None
    assert missing_extra(BrdfUsdError("bad input")) is None


def _pins(*names: str) -> list[str]:
    return [f"{name}=={metadata.version(name)}" for name in names]


@pytest.mark.slow
def test_a_fresh_venv_with_the_core_alone(tmp_path, merl):
    """``pip install --no-deps -e .`` plus the core's packages (this venv's versions, so that
    pip takes them from its cache or local index) into a new venv: no pxr, GL or OIIO there.
    About 30 s with a local wheel index (the installs), hence slow."""
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = str(env_dir / "bin" / "python")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    pip = [python, "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    steps = [[*pip, "--no-deps", "-e", str(ROOT)],
             [*pip, *_pins("numpy", "scipy", "numba", "llvmlite", "click", "tqdm",
                           "threadpoolctl", "filelock")]]
    for step in steps:
        done = subprocess.run(step, capture_output=True, text=True, timeout=600, env=env)
        if done.returncode and any(s in done.stderr for s in (
                "No matching distribution", "Could not fetch", "NewConnectionError")):
            pytest.skip(f"the core's packages cannot be installed here: {done.stderr[-300:]}")
        assert done.returncode == 0, done.stderr

    code = """
import json, sys
from importlib import metadata
import brdf_usd, brdf_usd.measured, brdf_usd.fit, brdf_usd.edit, brdf_usd.physics
missing = []
for name in ("pxr", "OpenImageIO", "moderngl", "MaterialX", "pyblish"):
    try:
        __import__(name)
    except ImportError:
        missing.append(name)
core = [r for r in metadata.requires("brdf_usd") if "extra ==" not in r]
print(json.dumps({"file": brdf_usd.__file__, "missing": missing, "core": core}))
"""
    checked = _python(code, python=python, env=env, cwd=tmp_path)
    assert checked.returncode == 0, checked.stderr
    data = json.loads(checked.stdout)
    assert Path(data["file"]).parent == ROOT / "brdf_usd"
    assert data["missing"] == ["pxr", "OpenImageIO", "moderngl", "MaterialX", "pyblish"]
    names = {r.split(">")[0].split("=")[0].split("<")[0].strip().lower() for r in data["core"]}
    assert names == {"numpy", "scipy", "numba", "threadpoolctl", "tqdm", "click", "filelock"}

    usdbrdf = str(env_dir / "bin" / "usdbrdf")
    preview = subprocess.run([usdbrdf, "preview", str(merl), "-o", str(tmp_path / "p.png")],
                             capture_output=True, text=True, timeout=300, env=env)
    _the_extra_line(preview, "preview", "preview", "moderngl")
    inspected = subprocess.run([usdbrdf, "inspect", str(merl)], capture_output=True, text=True,
                               timeout=300, env=env)
    assert inspected.returncode == 0 and "merl measured BRDF" in inspected.stdout
    # a colour edit needs no colour-science (OkLCh is written out in brdf_usd.colour)
    hue = subprocess.run([usdbrdf, "edit", str(merl), "--model", "ggx", "--hue", "specular=+60",
                          "-o", str(tmp_path / "hue.binary")],
                         capture_output=True, text=True, timeout=300, env=env)
    assert hue.returncode in (0, 1) and (tmp_path / "hue.binary").exists(), hue.stderr
