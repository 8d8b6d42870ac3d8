"""numba settings shared by the models' and the edit's kernels: task and block sizes, fastmath
flags, and their inputs' layout (:func:`frozen`).

Parallel drivers split the samples into tasks of ``CHUNK`` on the package's thread pool
(:func:`brdf_usd._parallel.chunked`; tables under ``PAR_MIN`` run serially: waking the threads
costs more than the pass); inside a task, blocks of ``BLOCK`` samples keep the per-sample
shapes in L1. ``FAST`` allows reassociation and reciprocal approximations only, so NaN and inf
keep their IEEE meaning.
"""

from __future__ import annotations

import math

import numpy as np

CHUNK = 1 << 15
PAR_MIN = 4 * CHUNK
BLOCK = 1024
FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
INV_PI = 1.0 / math.pi
#: numba options of a kernel's steps, the functions that only other kernels call: numba builds
#: neither a Python nor a C entry for them (a third of a small step's compile; calling one from
#: Python is then an error).
STEP = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}


def frozen(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous, read-only array (a view where it already is contiguous).

    The kernels get every input read-only: numba compiles a separate specialisation for each
    mix of writeable and read-only arrays (each costs the full compile of a kernel), and the
    sources differ (a file's table, a synthetic one, the cached geometry)."""
    out = np.ascontiguousarray(a).view()
    out.flags.writeable = False
    return out


class Specialised(dict):
    """Kernels specialised on constants, built on first use: ``table[key]`` is ``build(*key)``,
    a kernel whose ``key`` values (a model kind, a transfer, a factor layout) are constants of
    its closure.

    numba compiles a closure's constants in, prunes the branches they decide (only the model,
    transfer and layout a command uses are compiled, not every one behind a runtime branch),
    and caches each closure apart, keyed by its constants (ints and bools: their pickles are
    the cache key). A constant goes on to an inlined selector as it is (``_terms(kind, ...)``:
    pruned there too), and to a compiled callee as a plain value (``bool(c)``), not as numba's
    literal, so that one specialisation of the callee serves every caller."""

    def __init__(self, build):
        super().__init__()
        self._build = build

    def __missing__(self, key):
        return self.setdefault(key, self._build(*key))
