"""numba starts without importing scipy.linalg for its BLAS probe (brdf_usd._blas_probe), and
numba's own linear algebra still works in that process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

#: A fresh process: a kernel of the package (the GGX model's pass, which loads numba's CPU
#: target as every kernel does), then numba's np.dot, np.linalg.solve and np.convolve.
_CODE = textwrap.dedent("""
    import json, sys
    if sys.argv[1] == "preloaded":
        import scipy.linalg
    import numpy as np
    import brdf_usd
    from brdf_usd.models import MODELS
    from brdf_usd.models._kernels import model_rho
    n = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    rho = model_rho(MODELS["ggx"], {"diffuse": (0.5,) * 3, "specular": (0.04,) * 3,
                                    "roughness": 0.3}, n, n[::-1])
    after_kernel = "scipy.linalg" in sys.modules
    from numba import njit
    from numba.np import arraymath

    @njit(cache=False)
    def linear(a, b, x, y):
        return np.dot(a, b), np.linalg.solve(a, b[:, 0]), np.convolve(x, y)

    rng = np.random.default_rng(0)
    a = rng.random((4, 4)) + 4.0 * np.eye(4)
    b = rng.random((4, 2))
    x, y = rng.random(7), rng.random(3)
    dot, sol, conv = linear(a, b, x, y)
    print(json.dumps({
        "after_kernel": after_kernel,
        "have_blas": bool(arraymath._HAVE_BLAS),
        "rho": rho.tolist(),
        "dot": bool(np.allclose(dot, a @ b, rtol=1e-12)),
        "solve": bool(np.allclose(sol, np.linalg.solve(a, b[:, 0]), rtol=1e-12)),
        "convolve": bool(np.allclose(conv, np.convolve(x, y), rtol=1e-12)),
    }))
""")


def _run(mode: str, tmp_path) -> dict:
    r = subprocess.run([sys.executable, "-c", _CODE, mode], capture_output=True, text=True,
                       timeout=300, env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)})
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_kernel_loads_no_scipy_linalg_and_numba_linear_algebra_still_works(tmp_path):
    fresh = _run("fresh", tmp_path / "a")
    assert fresh["after_kernel"] is False  # the 0.15-0.35 s import is not made
    assert fresh["have_blas"] is False  # the skipped probe's answer...
    assert fresh["dot"] and fresh["solve"] and fresh["convolve"]  # ...which nothing needs
    preloaded = _run("preloaded", tmp_path / "b")
    assert preloaded["have_blas"] is True  # scipy.linalg already there: numba's own probe
    assert preloaded["dot"] and preloaded["solve"] and preloaded["convolve"]
    assert fresh["rho"] == preloaded["rho"]  # the kernels' results are the same
