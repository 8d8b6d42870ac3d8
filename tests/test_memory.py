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
