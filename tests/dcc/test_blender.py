"""The published demo in a real DCC: Blender (the ``bpy`` wheel, in its own venv) imports the
shot; each material arrives bound to its ball with the base colour of its fit.

The expected colour is the part of the (edited) fit's albedo that a base colour stands for:
F0 for a conductor (a fitted diffuse albedo under 2%), the diffuse albedo otherwise; Blender's
Principled BSDF base colour must be within 10% of it (of its brightest channel), with metallic
1 for conductors and 0 otherwise. The venv is made by ``.ci/setup`` (``.venv-dcc``, or the
interpreter named by ``BRDF_USD_BLENDER_PYTHON``); without one the test skips, and fails in CI.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.dcc, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


def _blender_python() -> Path:
    path = Path(os.environ.get("BRDF_USD_BLENDER_PYTHON", ROOT / ".venv-dcc" / "bin" / "python"))
    ok = path.is_file() and subprocess.run([str(path), "-c", "import bpy"],
                                           capture_output=True, timeout=120).returncode == 0
    if not ok:
        message = f"no Blender Python (bpy) at {path}: run .ci/setup"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return path


def _expected(stage_path: Path) -> dict[str, tuple[np.ndarray, float]]:
    """{material name: (expected base colour, expected metallic)} from the stage's fits."""
    from brdf_usd.usd import fallbacks as F
    from brdf_usd.usd import ops
    from brdf_usd.usd.stage import find_materials, open_stage

    out, stage = {}, open_stage(stage_path)
    for m in find_materials(stage):
        base, _, params = ops.resolve_edit(m)
        fb = F.ggx_like(base.model, params or base.params)
        diffuse, f0 = np.asarray(fb["diffuse"]), np.asarray(fb["specular"])
        conductor = diffuse.max() < 0.02
        out[m.name] = (f0, 1.0) if conductor else (diffuse, 0.0)
    return out


def test_blender_imports_the_published_demo_bound_and_in_colour(tmp_path):
    blender = _blender_python()
    demo = tmp_path / "demo"
    code = "import sys; from brdf_usd.cli import run; sys.argv[0] = 'usdbrdf'; run()"
    r = subprocess.run([sys.executable, "-c", code, "demo", str(demo), "--no-previews",
                        "--json"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    stage = demo / "shot.usda"
    r = subprocess.run([str(blender), str(HERE / "blender_import.py"), str(stage)],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path,
                       env={k: v for k, v in os.environ.items()
                            if not k.startswith(("PXR_", "PYTHON"))})
    assert r.returncode == 0, r.stderr[-2000:]
    line = next(x for x in r.stdout.splitlines() if x.startswith("RESULT "))
    seen = json.loads(line.removeprefix("RESULT "))
    expected = _expected(stage)
    assert set(seen["materials"]) >= set(expected), seen
    for name, (colour, metallic) in expected.items():
        got = seen["materials"][name]
        diff = np.abs(np.asarray(got["base_color"]) - colour)
        assert diff.max() <= 0.1 * colour.max(), (name, got["base_color"], colour.tolist())
        assert got["metallic"] == pytest.approx(metallic), name
        # the importer binds mesh materials: each ball has its own
        assert seen["meshes"][f"{name}_ball"] == [name], seen["meshes"]
