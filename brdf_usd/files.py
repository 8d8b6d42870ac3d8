"""File helpers: atomic writes and content hashes."""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from .errors import BrdfUsdError, FormatError, OutputError, SourceOverwriteError

log = logging.getLogger(__name__)

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def file_kind(mode: int) -> str:
    """What a ``st_mode`` that is not a regular file is, for error messages."""
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def open_regular(path: str | os.PathLike,
                 error: type[BrdfUsdError] = FormatError) -> tuple[BinaryIO, int]:
    """Open a regular file for reading; return ``(file, size)``.

    Race-free: the file is opened non-blocking (a FIFO would otherwise block the open forever)
    and its type taken from the open descriptor, so a folder, FIFO, device or socket (or a
    link to one, such as ``/dev/zero``) is refused before a byte is read. Raises ``error``
    naming the path: missing, not a regular file, or unreadable.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror})") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise error(f"{path}: is {file_kind(st.st_mode)}, not a regular file")
    with contextlib.suppress(AttributeError, OSError):
        os.set_blocking(fd, True)
    return os.fdopen(fd, "rb"), int(st.st_size)


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """True when ``a`` and ``b`` name one file: the same path, a (symbolic) link to it, or a
    hard link of it. A path that does not exist yet is compared by its resolved path."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return Path(a).resolve() == Path(b).resolve()


def refuse_overwrite(output: str | os.PathLike | None,
                     inputs: Iterator | list | tuple) -> None:
    """Raise :class:`SourceOverwriteError` when ``output`` is one of ``inputs`` (also through a
    link or as a hard link): checked by every command that writes, before it reads anything,
    so that no input is ever replaced by an output."""
    if output is None:
        return
    for src in inputs:
        if src is not None and same_file(output, src):
            via = "" if os.fspath(output) == os.fspath(src) else " (the same file, through a link)"
            raise SourceOverwriteError(f"{output}: is the input file {src}{via}; write to "
                                       "another path (inputs are never modified)")


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """Open a temporary file beside ``path``; on success it replaces ``path`` atomically.

    On any error the temporary file is removed and ``path`` is left as it was. A folder that
    cannot be written raises :class:`OutputError` naming it.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{path}: output folder {folder} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write to {folder} ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
        log.info("wrote %s", path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise OutputError(f"{path}: cannot write ({exc.strerror})") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a regular file's content (:func:`open_regular` refuses anything else)."""
    h = hashlib.sha256()
    f, _ = open_regular(path)
    with f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def jsonable(value):
    """``json.dumps`` default: numpy scalars and arrays, paths and tuples as plain JSON."""
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def sha256_bytes(data: bytes | memoryview) -> str:
    """Hex SHA-256 of bytes."""
    return hashlib.sha256(data).hexdigest()


# -- inter-process locks ---------------------------------------------------------------------

#: Bytes of the holder's pid record at the start of a lock file (padded, rewritten in place).
PID_BYTES = 20


def _check_lock_file(path: Path, what: str) -> None:
    """Refuse a lock file planted as a link: a symbolic link (its target would be opened) or a
    hard link (its other name's content would be written)."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISLNK(st.st_mode):
        raise OutputError(f"{path}: cannot open the {what} (it is a symbolic link; remove it)")
    if not stat.S_ISREG(st.st_mode):
        raise OutputError(f"{path}: cannot use the {what} (it is {file_kind(st.st_mode)}; "
                          "remove it)")
    if st.st_nlink != 1:
        raise OutputError(f"{path}: cannot use the {what} (it is a hard link, not a regular "
                          "file with one link; remove it)")


def _record_pid(fd: int, pid: str) -> None:
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, pid.ljust(PID_BYTES).encode()[:PID_BYTES])


def lock_holder(path: str | os.PathLike) -> str:
    """`` (pid N)`` of the process holding the lock at ``path`` when it recorded one, else
    ``""`` (for error messages; never fails)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return ""
    try:
        pid = os.read(fd, PID_BYTES).decode(errors="replace").strip()
    except OSError:
        return ""
    finally:
        os.close(fd)
    return f" (pid {pid})" if pid.isdigit() else ""


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike, wait: float | None = None, *,
                   what: str = "lock", busy=None) -> Iterator[Path]:
    """Hold an exclusive lock between processes on the file ``path`` (``filelock``: ``flock``
    on POSIX, ``LockFileEx`` on Windows, a soft lock file where neither exists); the system
    releases a native lock when its holder dies, even killed.

    ``wait``: seconds to wait for another holder (None: as long as it takes), then raise
    ``busy(holder)`` (a :class:`~brdf_usd.errors.BrdfUsdError` made from :func:`lock_holder`'s
    text), or :class:`TimeoutError`. A lock file planted as a symbolic or hard link is refused
    (:class:`~brdf_usd.errors.OutputError` naming ``what``) and its target never written; the
    file is never truncated, and holds the holder's pid while held (native locks).
    """
    import errno
    import warnings

    with warnings.catch_warnings():  # "only soft file lock is available": said in the docs
        warnings.simplefilter("ignore")
        import filelock

    path = Path(path)
    _check_lock_file(path, what)
    held: list[int] = []

    def acquired(fd: int) -> None:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:  # swapped in since the check
            raise OutputError(f"{path}: cannot use the {what} (it is a hard link, not a "
                              "regular file with one link; remove it)")
        _record_pid(fd, str(os.getpid()))
        held.append(fd)

    native = not issubclass(filelock.FileLock, filelock.SoftFileLock)
    lock = filelock.FileLock(str(path), timeout=-1 if wait is None else max(0.0, wait),
                             **({"on_acquired": acquired} if native else {}))
    try:
        lock.acquire()
    except filelock.Timeout:
        if busy is None:
            raise
        raise busy(lock_holder(path)) from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OutputError(f"{path}: cannot open the {what} (it is a symbolic link; "
                              "remove it)") from None
        raise OutputError(f"{path}: cannot open the {what} ({exc.strerror or exc})") from None
    try:
        yield path
    finally:
        for fd in held:
            with contextlib.suppress(OSError):
                _record_pid(fd, "")
        lock.release()
