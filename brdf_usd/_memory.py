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
