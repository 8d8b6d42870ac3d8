"""numba settings shared by the edit kernels: task and block sizes, fastmath flags.

Parallel drivers split the samples into tasks of ``CHUNK`` on the package's thread pool
(:func:`brdf_usd._parallel.chunked`; tables under ``PAR_MIN`` run serially: waking the threads
costs more than the pass); inside a task, blocks of ``BLOCK`` samples keep the per-sample
shapes in L1. ``FAST`` allows reassociation and reciprocal approximations only, so NaN and inf
keep their IEEE meaning.
"""

from __future__ import annotations

import math

CHUNK = 1 << 15
PAR_MIN = 4 * CHUNK
BLOCK = 1024
FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
INV_PI = 1.0 / math.pi
