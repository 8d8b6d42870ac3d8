"""Fitting measured files for a library build on a ``concurrent.futures`` executor: a process
pool of one-thread workers, or a Dask distributed cluster (its ``Client`` is such an executor).

:func:`fit_file` is the unit of work: a pure top-level function of a path and model names that
returns plain data (parameters, errors, hash, seconds), so tables never cross the wire
(:func:`fit_measured` is the same fit in the calling process, as ``usdbrdf db add`` makes it).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import Executor

from ..errors import DatabaseError, ParameterValueError

#: Environment that keeps BLAS and OpenMP pools at one thread in a worker.
ONE_THREAD_ENV = {v: "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                   "NUMBA_NUM_THREADS")}
#: Seconds a Dask scheduler has to answer.
DASK_TIMEOUT_S = 10.0


def one_thread() -> None:
    """Limit this worker to one BLAS thread and one numba thread (idempotent)."""
    for k, v in ONE_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    import numba

    numba.set_num_threads(1)


def fit_file(path: str, models: Sequence[str], metric: str = "log") -> dict:
    """Fit ``models`` to the measured file ``path`` in a worker (one thread: :func:`one_thread`).

    Returns
    -------
    ``{"path", "sha256", "format", "seconds", "fits": {model: Fit.to_dict()}}``
    (:func:`fit_measured`).
    """
    one_thread()
    return fit_measured(path, models, metric)


def fit_measured(path: str, models: Sequence[str], metric: str = "log") -> dict:
    """Fit ``models`` to the measured file ``path`` (in this process, as it is set up).

    Returns
    -------
    ``{"path", "sha256", "format", "seconds", "fits": {model: Fit.to_dict()}}``; a file whose
    content changes while it is read and fitted is a :class:`DatabaseError` (its hash is taken
    before and after), so a fit never carries the hash of other content.
    """
    from dataclasses import replace

    from ..files import sha256_file
    from ..fit import fit
    from ..measured import detect_format

    t0 = time.perf_counter()
    sha = sha256_file(path)
    measured = detect_format(path).read(path)
    if sha256_file(path) != sha:
        raise DatabaseError(f"{path}: changed while it was read; build again")
    fits = {}
    for model in models:
        fits[model] = replace(fit(measured, model=model, metric=metric),
                              measured_sha256=sha).to_dict()
    return {"path": str(path), "sha256": sha, "format": measured.format, "fits": fits,
            "seconds": time.perf_counter() - t0}


@contextlib.contextmanager
def executor(workers: int | None = None, dask: str | None = None,
             timeout: float = DASK_TIMEOUT_S) -> Iterator[Executor]:
    """A ``concurrent.futures`` executor for :func:`fit_file`.

    ``dask``: the address of a Dask distributed scheduler (``tcp://host:8786``), through its
    ``Client.get_executor()`` (``concurrent.futures`` futures; every call runs). A scheduler
    that does not answer within ``timeout`` seconds is a :class:`DatabaseError`. Otherwise a
    :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` processes (default: the CPU
    count), each limited to one thread.
    """
    if dask is not None:
        try:
            from distributed import Client
        except ImportError:
            raise DatabaseError("--dask needs Dask: pip install 'brdf_usd[cluster]'") from None
        try:
            client = Client(dask, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise DatabaseError(f"Dask scheduler {dask}: does not answer within {timeout:g} s "
                                f"({why[:120]})") from None
        try:
            yield client.get_executor(pure=False)
        finally:
            client.close()
        return
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    n = (os.cpu_count() or 1) if workers is None else int(workers)
    if n < 1:
        raise ParameterValueError(f"--workers {workers!r}: must be at least 1")
    # spawn: a fresh interpreter, not a fork of one holding USD and numba state
    with ProcessPoolExecutor(max_workers=n, mp_context=get_context("spawn"),
                             initializer=one_thread) as pool:
        yield pool
