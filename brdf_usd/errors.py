"""One root error with flat, specific subclasses.

Every message names the file, prim or parameter at fault and, where there is a choice, lists the
valid ones. The CLI turns any :class:`BrdfUsdError` into one line on stderr and exit code 2.
"""

from __future__ import annotations

from collections.abc import Iterable


class BrdfUsdError(Exception):
    """Root of every error this package raises on purpose."""


class FormatError(BrdfUsdError):
    """A measured file is truncated, malformed, or not the format it claims."""


class UnknownFormatError(BrdfUsdError):
    """No registered measured format recognises a file."""


class UnknownModelError(BrdfUsdError):
    """A model name is not in the registry."""


class UnknownParameterError(BrdfUsdError):
    """A parameter name is not one of the model's parameters."""


class ParameterValueError(BrdfUsdError):
    """A parameter value is malformed, not finite, or outside its bounds."""


class OutputError(BrdfUsdError):
    """An output file or folder cannot be written."""


class SourceOverwriteError(OutputError):
    """A write would replace an input: the measured file a BRDF was read or derived from, or
    any file a command reads (also through a link or a hard link)."""


class InstallError(BrdfUsdError):
    """The installation lacks files it ships (schemas, shader definitions)."""


class StageError(BrdfUsdError):
    """A USD stage is missing, cannot be opened, or is not as the contract expects."""


class AttributeTypeError(BrdfUsdError):
    """A stage attribute holds a value of another type than the contract's (a ``string`` for
    an asset, a ``double3`` delta of a scalar)."""


class PrimNotFoundError(BrdfUsdError):
    """A prim path names no measured material of the stage."""


class HashMismatchError(BrdfUsdError):
    """A measured file no longer matches the hash its fit or edit was made on."""


class ValidationError(BrdfUsdError):
    """A publish or validation check failed; nothing was written.

    ``problems``: one line per failed material (and per failed whole-publish check), for
    callers that report each (``usdbrdf publish`` prints one line on stderr for each).
    """

    def __init__(self, message: str, problems=()):
        super().__init__(message)
        self.problems = [str(p) for p in problems]


class RenderError(BrdfUsdError):
    """OpenGL/EGL is unavailable or a shader failed."""


class DatabaseError(BrdfUsdError):
    """A material database is missing, malformed, or has no such material."""


class PublishLockedError(BrdfUsdError):
    """Another publish of the same stage holds the lock."""


def choices(valid: Iterable[str]) -> str:
    """Format a list of valid choices for an error message: ``'a', 'b' or 'c'``."""
    items = [repr(str(v)) for v in valid]
    if not items:
        return "(none)"
    if len(items) == 1:
        return items[0]
    return ", ".join(items[:-1]) + " or " + items[-1]
