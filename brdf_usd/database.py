"""The material library under its first name: :mod:`brdf_usd.library` (the store, nearest
materials, large edits and interpolation) and :mod:`brdf_usd.models.space` (distances)."""

from __future__ import annotations

from .library import (
    INDEX_NAME,
    INDEX_VERSION,
    LOCK_NAME,
    MATERIALS_DIR,
    Database,
    DatabaseError,
    check_same_sampling,
    check_t,
    distance,
    edit_nearest,
    interpolate,
    interpolation_weights,
    lerp_params,
)

__all__ = [
    "INDEX_NAME",
    "INDEX_VERSION",
    "LOCK_NAME",
    "MATERIALS_DIR",
    "Database",
    "DatabaseError",
    "check_same_sampling",
    "check_t",
    "distance",
    "edit_nearest",
    "interpolate",
    "interpolation_weights",
    "lerp_params",
]
