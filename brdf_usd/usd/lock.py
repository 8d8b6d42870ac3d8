"""An advisory lock per stage, so concurrent publishes of one stage run one after the other.

The lock is :func:`brdf_usd.files.exclusive_lock` (``filelock``: ``flock`` on POSIX,
``LockFileEx`` on Windows) on ``.<root stem>.usdbrdf.lock`` beside the root layer: the system
releases it when its holder exits, even when killed, so a crashed publish never leaves a stale
lock. The holder's pid is written into the file (padded in place, never truncated) for the
error message. A link planted as the lock file (to ``~/precious``) is refused and its target
never written.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from ..errors import PublishLockedError
from ..files import exclusive_lock

#: Seconds a publish waits for another publish of the same stage by default.
DEFAULT_WAIT = 120.0


def lock_path(stage_path: str | os.PathLike) -> Path:
    p = Path(stage_path).resolve()
    return p.with_name(f".{p.stem}.usdbrdf.lock")


@contextlib.contextmanager
def stage_lock(stage_path: str | os.PathLike, wait: float = DEFAULT_WAIT) -> Iterator[Path]:
    """Hold the publish lock of a stage; wait up to ``wait`` seconds, then raise
    :class:`PublishLockedError` naming the stage and the holder."""
    path = lock_path(stage_path)

    def busy(holder: str) -> PublishLockedError:
        return PublishLockedError(
            f"{stage_path}: another publish{holder} holds {path}; waited {wait:g} s")

    with exclusive_lock(path, wait, what="publish lock", busy=busy):
        yield path
