"""The ``usdbrdf`` process's memory allocator settings (private; :func:`brdf_usd.cli.run`).

A command allocates and frees arrays of a few to a few tens of MB by the hundred (a MERL table
is 35 MB; its directions, geometry and temporaries as much again). glibc's defaults hand every
such array back to the kernel when it is freed (``mmap`` above a threshold that starts at
128 KB, and the top of the heap trimmed beyond twice that threshold), so the next one is fresh
memory: page faults, zeroed pages, and with numpy's transparent huge pages (it asks for them
on large arrays) huge pages zeroed one by one. On the 2-core benchmark VM that was most of the
system time of a one-shot ``usdbrdf fit`` (median 0.96 s of 1.8 s wall over 8 runs; 0.12 s
with the settings below, wall 0.96 s).

:func:`tune_malloc` keeps freed memory in the process for reuse instead: arrays up to 32 MB come
from the heap (``M_MMAP_THRESHOLD``, glibc's own ceiling for its adaptive threshold), and the
heap is not trimmed below 1 GB of free space (``M_TRIM_THRESHOLD``). The process keeps its peak
memory until it exits, which is what a one-shot command does anyway. Library users can get the
same in their own processes with ``MALLOC_MMAP_THRESHOLD_=33554432`` and
``MALLOC_TRIM_THRESHOLD_=1073741824`` in the environment; any such setting of theirs (or
``GLIBC_TUNABLES``) is left as it is.

:func:`no_huge_pages` turns off numpy's ``madvise(MADV_HUGEPAGE)`` on large arrays for the same
process. Huge pages pay off for a long-lived process that touches its memory many times; a
one-shot command touches most of it once, and on the benchmark VM (THP ``madvise`` mode, a
ballooned guest) each fresh huge page was slow to get once the machine had been idle for a few
seconds, as a farm job's machine is between jobs. Five alternating runs, 5 s apart: ``usdbrdf
edit`` 2.75 s (system 1.47 s) with them, 1.93 s (0.52 s) without; back to back 2.52 / 2.07 s;
``usdbrdf fit`` back to back 0.85 / 0.83 s, spaced 1.8-2.1 / 1.0-1.1 s. A user's own
``NUMPY_MADVISE_HUGEPAGE`` is left as it is; library users get the same with
``NUMPY_MADVISE_HUGEPAGE=0``.
"""

from __future__ import annotations

import os
import sys

#: glibc's mallopt parameters (malloc.h) and the values set.
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD = 32 << 20
TRIM_THRESHOLD = 1 << 30
_ENVIRONMENT = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_",
                "GLIBC_TUNABLES")
_done: list[bool] = []


def tune_malloc() -> bool:
    """Apply the settings of the module docstring once (glibc on Linux); True if applied."""
    if _done:
        return _done[0]
    applied = False
    if sys.platform.startswith("linux") and not any(os.environ.get(k) for k in _ENVIRONMENT):
        try:
            import ctypes

            mallopt = ctypes.CDLL(None).mallopt  # the process's own C library
            mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
            applied = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
                           and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
        except (OSError, AttributeError):  # not glibc: its defaults stay
            applied = False
    _done.append(applied)
    return applied


def no_huge_pages() -> bool:
    """Turn numpy's huge-page advice off once numpy loads (see the module docstring), unless
    ``NUMPY_MADVISE_HUGEPAGE`` is set; True if it will be or was turned off."""
    if os.environ.get("NUMPY_MADVISE_HUGEPAGE"):
        return False
    from ._imports import when_imported

    when_imported("numpy", _advise_no_huge_pages)
    return True


def _advise_no_huge_pages() -> None:
    import numpy

    core = getattr(numpy, "_core", None) or numpy.core  # numpy 2, numpy 1
    switch = getattr(core.multiarray, "_set_madvise_hugepage", None)
    if switch is not None:  # (a numpy without it keeps its default)
        switch(False)
