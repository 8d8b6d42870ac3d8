"""The one protocol every measured format implements.

A measured BRDF is a set of coefficients ``c_k`` (N, 3), each tied to a direction pair
``(wi_k, wo_k)`` and a linear factor ``s_k`` with ``c_k = s_k * rho(wi_k, wo_k)``. Fitting,
editing, validation and previews only use this protocol, never a format's internals.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from functools import cached_property
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..errors import SourceOverwriteError
from ..files import atomic_write, same_file

#: Largest magnitude of a stored value read (BRDF values in 1/sr, and the densities of a
#: format's own tables): real measurements peak near 1e4; beyond this, sums and squares of a
#: table leave floating-point range, so a file holding more is refused naming the field.
MAX_VALUE = 1e12


def check_range(values: np.ndarray, where: str, what: str) -> None:
    """Raise :class:`~brdf_usd.errors.FormatError` naming the file ``where`` and the field
    ``what`` when a value of ``values`` is NaN, infinite or beyond :data:`MAX_VALUE`."""
    from ..errors import FormatError

    values = np.asarray(values)
    if values.size == 0:
        return
    if values.dtype.kind == "f":  # two reductions, no temporaries (NaN propagates to both)
        lo, hi = np.min(values), np.max(values)
        if lo >= -MAX_VALUE and hi <= MAX_VALUE:
            return
    with np.errstate(invalid="ignore", over="ignore"):
        bad = ~(np.abs(values) <= MAX_VALUE)  # (NaN compares False)
    if bad.any():
        flat = np.asarray(values).reshape(-1)
        first = int(np.flatnonzero(bad.reshape(-1))[0])
        raise FormatError(f"{where}: {what} holds {int(bad.sum())} non-finite or out-of-range "
                          f"values (NaN, inf, or beyond +-{MAX_VALUE:g}), the first "
                          f"{float(flat[first]):.3g} at index {first}")


class MeasuredBrdf(ABC):
    """A measured BRDF in its native basis.

    Subclasses set :attr:`format` and :attr:`extensions` and implement the abstract methods.
    Arrays returned by the properties are cached and must be treated as read-only.
    """

    #: Short format name stored in USD (``brdf:measured:format``).
    format: ClassVar[str]
    #: File extensions, with the dot, the first being the canonical one.
    extensions: ClassVar[tuple[str, ...]]

    #: The file this BRDF was read from, if any.
    path: Path | None = None
    #: The file it was derived from (by :meth:`replace`, e.g. an edit), if any.
    source: Path | None = None

    # -- reading and writing -------------------------------------------------------------

    @classmethod
    @abstractmethod
    def sniff(cls, head: bytes) -> bool:
        """True when the first bytes of a file look like this format."""

    @classmethod
    @abstractmethod
    def read(cls, path: str | os.PathLike) -> MeasuredBrdf:
        """Read a file; raise :class:`~brdf_usd.errors.FormatError` naming it when malformed."""

    @abstractmethod
    def to_bytes(self) -> bytes | bytearray:
        """The file content in this format (any bytes-like object)."""

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically (temporary file in the same folder, then rename); return the path.

        Raises :class:`~brdf_usd.errors.SourceOverwriteError` when ``path`` is the file this
        BRDF was read or derived from (also through a link): the source is never modified.
        """
        path = Path(path)
        for src in (self.path, self.source):
            if src is not None and same_file(path, src):
                raise SourceOverwriteError(
                    f"{path}: is the source file {src} of this BRDF; save to another path (the "
                    "source measured file is never modified)")
        data = self.to_bytes()
        with atomic_write(path) as f:
            f.write(data)
        return path

    # -- the coefficient view ------------------------------------------------------------

    @property
    @abstractmethod
    def coefficients(self) -> np.ndarray:
        """Coefficients c (N, 3) in the format's own units (a read-only view)."""

    @property
    @abstractmethod
    def valid(self) -> np.ndarray:
        """(N, 3) bool: which coefficients are measured. Unmeasured ones are never changed."""

    @property
    @abstractmethod
    def factors(self) -> np.ndarray:
        """Linear factors s, broadcastable to (N, 3), with c = s * rho(wi, wo)."""

    @abstractmethod
    def _directions(self) -> tuple[np.ndarray, np.ndarray]:
        """Compute the sample direction pairs (wi (N, 3), wo (N, 3))."""

    @abstractmethod
    def _weights(self) -> np.ndarray:
        """Compute the solid-angle measure (N,) in sr^2 that each sample stands for."""

    def _derived(self, other: MeasuredBrdf) -> MeasuredBrdf:
        """``other`` marked as derived from this BRDF's file (for :meth:`save`'s check)."""
        other.source = self.source or self.path
        return other

    @abstractmethod
    def replace(self, coefficients: np.ndarray, *, merged: bool = False) -> MeasuredBrdf:
        """A new BRDF of the same format and sampling with other coefficients (N, 3).

        Unmeasured coefficients keep their stored values whatever ``coefficients`` holds there.
        ``merged=True`` says the caller already kept them (as the edit kernels do), so a format
        may adopt the array without merging or copying; the caller must not modify it after.
        """

    @abstractmethod
    def evaluate(
        self, wi: np.ndarray, wo: np.ndarray, interpolation: str = "linear"
    ) -> np.ndarray:
        """rho(wi, wo) in 1/sr, (..., 3); ``interpolation`` is ``"linear"`` or ``"nearest"``.

        Directions below the horizon and unmeasured regions evaluate to 0; non-finite
        directions (NaN/inf) evaluate to NaN.
        """

    # -- derived, cached -----------------------------------------------------------------

    @cached_property
    def directions(self) -> tuple[np.ndarray, np.ndarray]:
        """Sample direction pairs (wi (N, 3), wo (N, 3)) of the coefficients."""
        wi, wo = self._directions()
        wi.flags.writeable = False
        wo.flags.writeable = False
        return wi, wo

    @cached_property
    def weights(self) -> np.ndarray:
        """Solid-angle measure (N,) in sr^2 each sample stands for (quadrature weights)."""
        w = self._weights()
        w.flags.writeable = False
        return w

    @property
    def samples(self) -> np.ndarray:
        """rho at the sample directions, c / s, (N, 3); unmeasured entries are NaN."""
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = self.coefficients / self.factors
        return np.where(self.valid, rho, np.nan)

    @property
    def incident_slices(self) -> np.ndarray | None:
        """Elevations (T,) in radians of the incident slices, where the format measures per
        incident direction (RGL's ``theta_i`` rows); None where its samples spread over every
        incident angle (MERL's bins). An edit keeps its energy slice by slice where there are
        slices (:mod:`brdf_usd.edit.energy`)."""
        return None

    def __len__(self) -> int:
        return self.coefficients.shape[0]

    def __repr__(self) -> str:
        where = f" from {self.path}" if self.path else ""
        return f"<{type(self).__name__} {len(self)} coefficients{where}>"
