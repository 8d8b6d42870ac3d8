"""brdf_usd: differential editing of measured BRDFs in USD pipelines.

Fit an analytic model to a measured BRDF, edit the fitted parameters, and carry the edit into the
measured data itself: the change from ``rho(p_fit)`` to ``rho(p_edit)`` transferred onto every
measured coefficient (:mod:`brdf_usd.edit.transfer`; Tsirikoglou et al. 2016, "Differential
appearance editing for measured BRDFs").

>>> import brdf_usd
>>> m = brdf_usd.load("gold.binary")                         # doctest: +SKIP
>>> f = brdf_usd.fit(m, model="ggx", metric="log")           # doctest: +SKIP
>>> e = brdf_usd.edit(m, f, {"roughness": 0.2})              # doctest: +SKIP
>>> e.save("gold_edited.binary")                             # doctest: +SKIP

Importing the package registers the ``usdBrdf`` codeless USD schemas with USD's plugin registry
(before anything builds the schema registry). Heavy modules load lazily.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

from .errors import BrdfUsdError

__version__ = "0.1.0"


def _register_schemas() -> None:
    try:
        from .usd.schema import register
    except ImportError:  # the USD layer is optional at import time (e.g. during a partial build)
        return
    register()


_register_schemas()

# ``brdf_usd.edit`` and ``brdf_usd.fit`` are the front functions, and also the names of their
# packages. Python sets a parent's attribute to a submodule only when it first loads it, so the
# two (light, numpy-free) packages are loaded here and their names then bound to the functions:
# a later ``import brdf_usd.edit`` (or ``from brdf_usd.edit import ...``) leaves them as they are.
from . import edit as _edit_package  # noqa: E402
from . import fit as _fit_package  # noqa: E402

edit = _edit_package.edit
fit = _fit_package.fit
del _edit_package, _fit_package

_LAZY = {
    "load": ("brdf_usd.measured", "load"),
    "MeasuredBrdf": ("brdf_usd.measured", "MeasuredBrdf"),
    "MODELS": ("brdf_usd.models", "MODELS"),
    "Fit": ("brdf_usd.fit", "Fit"),
}

if TYPE_CHECKING:
    from .fit import Fit
    from .measured import MeasuredBrdf, load
    from .models import MODELS


def __getattr__(name: str):
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'brdf_usd' has no attribute {name!r}") from None
    value = getattr(import_module(module), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + list(_LAZY))


__all__ = ["MODELS", "BrdfUsdError", "Fit", "MeasuredBrdf", "__version__", "edit", "fit", "load"]
