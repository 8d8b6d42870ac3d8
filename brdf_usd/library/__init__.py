"""The material library's work: filling it (:mod:`.build`: ``db build`` from folders on an
executor, ``db add`` of named files), converting a JSON material folder of an earlier usdbrdf
once (:mod:`.convert`) and the fitting worker and executors (:mod:`.worker`); interpolation
through the fits and the blend of measured tables it and large edits share are an edit's
(:mod:`brdf_usd.edit.interpolate`, re-exported here). The library itself is one USD stage,
read and written by :mod:`brdf_usd.usd.library`; parameter-space distances and the
nearest-neighbour index are the models' (:mod:`brdf_usd.models.space`); large edits through the
library are :mod:`brdf_usd.usd.large_edit`.
"""

from __future__ import annotations

from ..edit.interpolate import blend_tables, check_same_sampling, interpolate, interpolation_weights
from ..errors import DatabaseError
from ..models.space import check_t, distance, lerp_params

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
