"""The library's names under their first module name: interpolation through the fits and the
parameter space (:mod:`brdf_usd.library`, :mod:`brdf_usd.models.space`). The material library
itself is a USD stage (:mod:`brdf_usd.usd.library`, ``usdbrdf db``); the JSON folder this module
once stored is converted with ``usdbrdf db convert`` (:mod:`brdf_usd.library.convert`)."""

from __future__ import annotations

from .library import *  # noqa: F403
from .library import __all__  # noqa: F401
