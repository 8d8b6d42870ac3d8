"""Conversion between measured formats: RGL -> MERL and MERL -> RGL by resampling, MERL -> MERL
and RGL -> RGL by re-saving (the same sampling, e.g. after an edit).

Any format resamples to MERL at the MERL bin centres; any isotropic RGB format resamples to RGL
with a parameterisation built for its own lobe (:mod:`brdf_usd.measured.rgl.writer`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ..errors import OutputError, UnknownFormatError, choices
from ..files import refuse_overwrite
from .base import MeasuredBrdf
from .merl import MerlBrdf, bin_directions
from .rgl import RglBrdf

#: Output format by extension.
OUTPUT_EXTENSIONS = {".binary": "merl", ".merl": "merl", ".bsdf": "rgl"}


def to_merl(measured: MeasuredBrdf) -> MerlBrdf:
    """Resample a measured BRDF at the MERL bin centres with ``measured.evaluate``.

    Bins whose directions are below the horizon, or (RGL) whose nearest sample is not
    measured, become unmeasured (raw -1). A MERL table is returned as it is.
    """
    if isinstance(measured, MerlBrdf):
        return measured
    wi, wo = bin_directions()
    if isinstance(measured, RglBrdf):
        rho, ok = measured.evaluate_measured(wi, wo)
    else:
        rho = measured.evaluate(wi, wo)
        ok = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    ok &= np.isfinite(rho).all(axis=1)
    return MerlBrdf.from_values(np.where(ok[:, None], rho, 0.0), ok)


def to_rgl(measured: MeasuredBrdf) -> RglBrdf:
    """Resample a measured BRDF as an RGL tensor file (:func:`~.rgl.writer.resample`), an
    RGL file being returned as it is."""
    if isinstance(measured, RglBrdf):
        return measured
    from .rgl.writer import resample

    return resample(measured)


def output_format(path: str | os.PathLike) -> str:
    """The output format named by a path's extension; the error lists the valid ones."""
    ext = Path(path).suffix.lower()
    try:
        return OUTPUT_EXTENSIONS[ext]
    except KeyError:
        raise UnknownFormatError(
            f"{path}: no measured format writes {ext or 'files without an extension'!r}; "
            f"valid output extensions: {choices(OUTPUT_EXTENSIONS)}"
        ) from None


def convert(in_path: str | os.PathLike, out_path: str | os.PathLike) -> dict:
    """Convert the measured file ``in_path`` to ``out_path``, the format from its extension.

    RGL -> MERL resamples (:func:`to_merl`), MERL -> RGL too (:func:`to_rgl`); MERL -> MERL
    and RGL -> RGL re-save. The output is
    written atomically once everything is computed (never a partial file) and the input is
    never modified. Returns a summary (formats, sizes, measured fraction, seconds).
    """
    from . import load

    t0 = time.perf_counter()
    in_path, out_path = Path(in_path), Path(out_path)
    fmt = output_format(out_path)
    refuse_overwrite(out_path, [in_path])
    measured = load(in_path)
    if fmt == "rgl" and getattr(measured, "isotropic", True) is False:
        raise OutputError(
            f"{out_path}: cannot write anisotropic {measured.format} data as an RGL tensor "
            f"file (this writer makes isotropic files, phi_i with one entry); valid outputs for "
            f"{in_path.name}: {choices(e for e, f in OUTPUT_EXTENSIONS.items() if f == 'merl')}"
        )
    if fmt == "merl":
        result = to_merl(measured)
    elif isinstance(measured, RglBrdf):
        result = measured
    else:
        result = to_rgl(measured)
    result.save(out_path)
    measured_fraction = float(np.mean(result.valid[:, 0]))
    return {
        "input": str(in_path),
        "input_format": measured.format,
        "output": str(out_path),
        "output_format": result.format,
        "coefficients": len(result),
        "measured_fraction": measured_fraction,
        "bytes": out_path.stat().st_size,
        "resampled": result is not measured,
        "seconds": time.perf_counter() - t0,
    }


__all__ = ["OUTPUT_EXTENSIONS", "convert", "output_format", "to_merl", "to_rgl"]
