"""An advisory lock per stage, so concurrent publishes of one stage run one after the other.

The lock is ``fcntl.flock`` on ``.<root stem>.usdbrdf.lock`` beside the root layer: the kernel
releases it when its holder exits, even when killed, so a crashed publish never leaves a stale
lock. The holder's pid is written into the file for the error message.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from pathlib import Path

from ..errors import OutputError, PublishLockedError

#: Seconds a publish waits for another publish of the same stage by default.
DEFAULT_WAIT = 120.0


def lock_path(stage_path: str | os.PathLike) -> Path:
    p = Path(stage_path).resolve()
    return p.with_name(f".{p.stem}.usdbrdf.lock")


@contextlib.contextmanager
def stage_lock(stage_path: str | os.PathLike, wait: float = DEFAULT_WAIT) -> Iterator[Path]:
    """Hold the publish lock of a stage; wait up to ``wait`` seconds, then raise
    :class:`PublishLockedError` naming the stage and the holder."""
    import fcntl

    path = lock_path(stage_path)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create the publish lock ({exc.strerror})") from None
    try:
        deadline = time.monotonic() + max(0.0, wait)
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    holder = _holder(path)
                    raise PublishLockedError(
                        f"{stage_path}: another publish{holder} holds {path}; waited {wait:g} s"
                    ) from None
                time.sleep(0.05)
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        try:
            yield path
        finally:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _holder(path: Path) -> str:
    try:
        pid = path.read_text().strip()
    except OSError:
        return ""
    return f" (pid {pid})" if pid else ""
