"""Measured BRDF formats behind one protocol, and :func:`load` that picks the format."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from ..errors import FormatError, UnknownFormatError, choices
from ..files import open_regular
from .base import MeasuredBrdf
from .merl import MerlBrdf
from .rgl import RglBrdf

log = logging.getLogger(__name__)

#: Registered formats by name.
FORMATS: dict[str, type[MeasuredBrdf]] = {"merl": MerlBrdf, "rgl": RglBrdf}


def format_class(name: str) -> type[MeasuredBrdf]:
    """The format class for a name; the error lists the valid names."""
    try:
        return FORMATS[name]
    except KeyError:
        raise UnknownFormatError(
            f"unknown measured format {name!r}; valid formats: {choices(FORMATS)}"
        ) from None


def detect_format(path: str | os.PathLike) -> type[MeasuredBrdf]:
    """The format of a file from its content, its extension breaking ties."""
    path = Path(path)
    f, _ = open_regular(path)  # a FIFO, device or folder is refused before it is read
    try:
        with f:
            head = f.read(64)
    except OSError as exc:
        raise FormatError(f"{path}: cannot read ({exc.strerror})") from None
    for cls in FORMATS.values():
        if cls.sniff(head):
            return cls
    by_ext = [c for c in FORMATS.values() if path.suffix.lower() in c.extensions]
    if by_ext:
        # The extension names a format the content does not match: its reader says why.
        return by_ext[0]
    exts = [e for c in FORMATS.values() for e in c.extensions]
    raise UnknownFormatError(
        f"{path}: not a measured BRDF file of any known format; valid extensions: {choices(exts)}"
    )


def load(path: str | os.PathLike) -> MeasuredBrdf:
    """Read a measured BRDF file, its format found from content and extension."""
    measured = detect_format(path).read(path)
    log.info("read %s (%s)", path, measured.format)
    return measured


__all__ = [
    "FORMATS", "MeasuredBrdf", "MerlBrdf", "RglBrdf", "detect_format", "format_class", "load"
]
