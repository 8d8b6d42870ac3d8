"""The material library's work: filling it (:mod:`.build`: ``db build`` from folders on an
executor, ``db add`` of named files), converting a JSON material folder of an earlier usdbrdf
once (:mod:`.convert`), the fitting worker and executors (:mod:`.worker`), and interpolation
through the fits with the blend of measured tables it and large edits share
(:mod:`.interpolate`). The library itself is one USD stage, read and written by
:mod:`brdf_usd.usd.library`; parameter-space distances and the nearest-neighbour index are the
models' (:mod:`brdf_usd.models.space`); large edits through the library are
:mod:`brdf_usd.usd.large_edit`.
"""

from __future__ import annotations

from ..errors import DatabaseError
from ..models.space import check_t, distance, lerp_params
from .interpolate import blend_tables, check_same_sampling, interpolate, interpolation_weights

__all__ = [
    "DatabaseError",
    "blend_tables",
    "check_same_sampling",
    "check_t",
    "distance",
    "interpolate",
    "interpolation_weights",
    "lerp_params",
]
