"""Parallel passes of the package's kernels (private): serial numba kernels over chunks of
samples, run on a thread pool.

A kernel is a serial, ``nogil`` numba function ``kernel(start, stop, *args)`` over the samples
``[start, stop)``; :func:`chunked` splits ``[0, n)`` into chunks and runs them on every core.
This replaces numba's ``parallel=True`` (``prange``): a parallel kernel costs several times a
serial one's compile time (the parfor passes, and a copy of the serial body per caller), which a
one-shot process pays on first use, and numba's fallback threading layer (workqueue) must not be
entered from two threads at once, which needed a lock around every launch. Threads releasing
the GIL do as well on these memory-bound passes, and the pool may be used from any thread.

:data:`LOCK` remains for the kernels that still use ``parallel=True``: they are launched under
it (the editor's server is threaded; publish validates and extracts two items at a time).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

#: Re-entrant: a pass may first build a cache with another kernel.
LOCK = threading.RLock()
#: Samples per task of :func:`chunked`.
CHUNK = 1 << 15

_pool: list[ThreadPoolExecutor] = []
_inside = threading.local()


def workers() -> int:
    """Threads of the pool: ``NUMBA_NUM_THREADS`` if set (numba's own knob), else the cores
    this process may run on."""
    env = os.environ.get("NUMBA_NUM_THREADS", "")
    if env.isdigit() and int(env) > 0:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _executor() -> ThreadPoolExecutor:
    with LOCK:
        if not _pool:
            _pool.append(ThreadPoolExecutor(workers(), thread_name_prefix="brdf_usd",
                                            initializer=_mark))
        return _pool[0]


def _mark() -> None:
    _inside.active = True


def chunked(kernel: Callable, n: int, *args, chunk: int = CHUNK) -> list:
    """``[kernel(start, stop, *args) for each chunk of [0, n)]``, the chunks on the pool's
    threads (in order; serially where there is one chunk or one core, or from a pool thread)."""
    return over(kernel, [(lo, min(n, lo + chunk)) for lo in range(0, n, max(1, chunk))], *args)


def over(kernel: Callable, bounds, *args) -> list:
    """``[kernel(lo, hi, *args) for (lo, hi) in bounds]``, on the pool as :func:`chunked`."""
    bounds = [(int(lo), int(hi)) for lo, hi in bounds]
    if len(bounds) <= 1 or workers() == 1 or getattr(_inside, "active", False):
        return [kernel(lo, hi, *args) for lo, hi in bounds]
    futures = [_executor().submit(kernel, lo, hi, *args) for lo, hi in bounds]
    return [f.result() for f in futures]
