"""The EGL context: one per process, reused; a clear error where EGL is unusable."""

from __future__ import annotations

import os
import subprocess
import sys

from brdf_usd.render.context import device_name, egl_status, get_context


def test_one_context_reused(gl):
    assert get_context() is gl
    ok, renderer = egl_status()
    assert ok and renderer == device_name(gl) == gl.info["GL_RENDERER"]
    assert gl.version_code >= 330


def _without_egl_driver(code: str) -> subprocess.CompletedProcess:
    # glvnd's libEGL with no vendor library: a real EGL that finds no driver or device.
    env = dict(os.environ, __EGL_VENDOR_LIBRARY_FILENAMES="/nonexistent/none.json",
               EGL_PLATFORM="surfaceless")
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=60)


def test_unusable_egl_says_what_to_install(gl):
    code = (
        "from brdf_usd.errors import RenderError\n"
        "from brdf_usd.render.context import get_context\n"
        "try:\n    get_context()\nexcept RenderError as e:\n    print('ERR', e)\n"
        "else:\n    print('OK')\n"
    )
    r = _without_egl_driver(code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ERR"), r.stdout
    assert "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri" in r.stdout
    assert "EGL" in r.stdout


def test_without_egl_everything_else_works(gl, tmp_path):
    """Slices, images and the CLI's error: no context needed, one line and exit 2 to render."""
    code = (
        "import numpy as np\n"
        "from brdf_usd.render.previews import Shading\n"
        "from brdf_usd.render.sheet import brdf_slice\n"
        "from brdf_usd.render import images\n"
        "s = brdf_slice(Shading('analytic', 'ggx'), 8)\n"
        f"images.write_image_pair({str(tmp_path / 'a.png')!r}, s)\n"
        "from brdf_usd.cli import main\n"
        "from brdf_usd.measured.merl import MerlBrdf, N_BINS\n"
        f"MerlBrdf(np.ones((3, N_BINS))).save({str(tmp_path / 't.binary')!r})\n"
        f"raise SystemExit(main(['preview', {str(tmp_path / 't.binary')!r}, '-o', "
        f"{str(tmp_path / 'p.png')!r}, '--size', '8']))\n"
    )
    r = _without_egl_driver(code)
    assert (tmp_path / "a.png").is_file() and (tmp_path / "a.exr").is_file()
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("usdbrdf: error:") and "libegl1" in lines[0]
    assert not (tmp_path / "p.png").exists()
