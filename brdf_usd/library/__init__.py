"""The library of measured materials: the JSON store and its nearest materials
(:mod:`.store`), interpolation through the fits (:mod:`.interpolate`), the fitting worker and
executors of library builds (:mod:`.worker`); parameter-space distances and the
nearest-neighbour index are the models' (:mod:`brdf_usd.models.space`), the USD library stage
is :mod:`brdf_usd.usd.library`."""

from __future__ import annotations

from ..errors import DatabaseError
from ..models.space import check_t, distance, lerp_params
from .interpolate import blend_tables, check_same_sampling, interpolate, interpolation_weights
from .store import INDEX_NAME, INDEX_VERSION, LOCK_NAME, MATERIALS_DIR, Database, edit_nearest

__all__ = [
    "INDEX_NAME",
    "INDEX_VERSION",
    "LOCK_NAME",
    "MATERIALS_DIR",
    "Database",
    "DatabaseError",
    "blend_tables",
    "check_same_sampling",
    "check_t",
    "distance",
    "edit_nearest",
    "interpolate",
    "interpolation_weights",
    "lerp_params",
]
