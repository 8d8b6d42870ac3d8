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
