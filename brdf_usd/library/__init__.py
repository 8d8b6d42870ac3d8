"""The library of measured materials: the store and its nearest materials (:mod:`.store`),
interpolation through the fits (:mod:`.interpolate`); parameter-space distances are the
models' (:mod:`brdf_usd.models.space`)."""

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
