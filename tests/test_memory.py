"""The usdbrdf process's allocator settings (brdf_usd._memory): applied once on glibc, never
over the user's own malloc settings."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CODE = "from brdf_usd._memory import tune_malloc; print(tune_malloc(), tune_malloc())"


def _run(env: dict) -> str:
    r = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=60,
                       env={k: v for k, v in {**os.environ, **env}.items() if v is not None})
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_applied_once_on_glibc():
    clean = {k: None for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_",
                               "MALLOC_TOP_PAD_", "GLIBC_TUNABLES")}
    assert _run(clean) == "True True"


def test_the_users_own_settings_are_kept():
    assert _run({"MALLOC_TRIM_THRESHOLD_": "131072"}) == "False False"
    assert _run({"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=131072"}) == "False False"


#: Prints whether numpy advises huge pages when the process exits (after ``code`` ran; the
#: switch returns its old value), importing numpy only then.
SWITCH = ("import atexit; atexit.register(lambda: print('huge pages', (getattr(__import__("
          "'numpy'), '_core', None) or __import__('numpy').core).multiarray"
          "._set_madvise_hugepage(1))); ")


def _switch_after(code: str, env: dict) -> list[str]:
    r = subprocess.run([sys.executable, "-c", SWITCH + code], capture_output=True, text=True,
                       timeout=60,
                       env={k: v for k, v in {**os.environ, **env}.items() if v is not None})
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()


def test_the_cli_process_asks_numpy_for_no_huge_pages():
    run = "import sys; sys.argv = ['usdbrdf', '--version']; from brdf_usd.cli import run; run()"
    assert _switch_after(run, {"NUMPY_MADVISE_HUGEPAGE": None})[-1] == "huge pages False"
    # a library user's process keeps numpy's default
    assert _switch_after("import brdf_usd", {"NUMPY_MADVISE_HUGEPAGE": None}) == [
        "huge pages True"]


def test_no_huge_pages_waits_for_numpy_and_keeps_the_users_setting():
    code = ("import sys; from brdf_usd._memory import no_huge_pages; print(no_huge_pages(), "
            "'numpy' in sys.modules); import numpy")
    assert _switch_after(code, {"NUMPY_MADVISE_HUGEPAGE": None}) == [
        "True False", "huge pages False"]
    assert _switch_after(code, {"NUMPY_MADVISE_HUGEPAGE": "1"}) == [
        "False False", "huge pages True"]
