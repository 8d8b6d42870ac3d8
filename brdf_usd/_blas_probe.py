"""numba's start-up without the ``scipy.linalg`` import of its BLAS probe (private; applied when
numba first loads).

When numba's CPU target first loads (a process's first kernel call or cache load), its module
``numba.np.arraymath`` asks whether BLAS is there by importing ``scipy.linalg.cython_blas``,
which loads all of ``scipy.linalg``: 0.15-0.35 s of every fresh process that runs a kernel (a
one-shot edit, a publish hook) on the 2-core benchmark VM, for a flag that only numba's own
inner products of ``np.correlate`` and ``np.convolve`` read (they fall back to a loop without
it). The package's kernels call no BLAS. :func:`skip_probe` imports ``arraymath`` with the
probe answering "no BLAS"; numba's linear algebra (``np.dot``, ``np.linalg``) checks for BLAS
again when it compiles, through the real probe, and works as before. Where ``arraymath`` or
``scipy.linalg`` is already loaded, nothing changes.
"""

from __future__ import annotations

import sys


def _no_blas() -> None:
    raise ImportError("numba's start-up BLAS probe skipped by brdf_usd")


def skip_probe() -> bool:
    """Import ``numba.np.arraymath`` with its BLAS probe skipped; True if it was skipped."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return False
    try:
        from numba.np import linalg
    except ImportError:  # a numba without it: its own start-up, as it is
        return False
    probe = getattr(linalg, "ensure_blas", None)
    if probe is None:
        return False
    linalg.ensure_blas = _no_blas
    try:
        from numba.np import arraymath
    finally:
        linalg.ensure_blas = probe
    if getattr(arraymath, "ensure_blas", None) is _no_blas:
        arraymath.ensure_blas = probe  # any later check is the real one
    return True
