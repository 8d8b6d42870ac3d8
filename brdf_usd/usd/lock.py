"""An advisory lock per stage, so concurrent publishes of one stage run one after the other.

The lock is ``fcntl.flock`` on ``.<root stem>.usdbrdf.lock`` beside the root layer: the kernel
releases it when its holder exits, even when killed, so a crashed publish never leaves a stale
lock. The holder's pid is written into the file (padded in place, never truncated) for the
error message. POSIX only (``fcntl``).

The lock file is opened without following a symbolic link (``O_NOFOLLOW``) and must be a
regular file with one link, so a link planted there (to ``~/precious``) is refused and its
target never written.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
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
    fd = _open_lock(path)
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
        _write_pid(fd, str(os.getpid()))
        try:
            yield path
        finally:
            with contextlib.suppress(OSError):
                _write_pid(fd, "")
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


#: Bytes of the pid record (a pid padded with spaces): rewritten in place, never truncated.
PID_BYTES = 20


def _open_lock(path: Path) -> int:
    """Open (or create) the lock file without following links; refuse anything but a regular
    file with a single link (a hard link to another file would have that file written)."""
    flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        why = ("it is a symbolic link; remove it" if exc.errno == errno.ELOOP
               else exc.strerror)
        raise OutputError(f"{path}: cannot open the publish lock ({why})") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
        os.close(fd)
        what = "not a regular file" if not stat.S_ISREG(st.st_mode) else "a hard link"
        raise OutputError(f"{path}: cannot use the publish lock (it is {what}; remove it)")
    return fd


def _write_pid(fd: int, pid: str) -> None:
    os.pwrite(fd, pid.ljust(PID_BYTES).encode()[:PID_BYTES], 0)


def _holder(path: Path) -> str:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return ""
    try:
        pid = os.pread(fd, PID_BYTES, 0).decode(errors="replace").strip()
    except OSError:
        return ""
    finally:
        os.close(fd)
    return f" (pid {pid})" if pid else ""
