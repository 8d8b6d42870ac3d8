"""The material library under its first name: :mod:`brdf_usd.library` (the store, nearest
materials, large edits and interpolation) and :mod:`brdf_usd.models.space` (distances)."""

from __future__ import annotations

from .library import *  # noqa: F403
from .library import __all__  # noqa: F401
