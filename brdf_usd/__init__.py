"""brdf_usd: differential editing of measured BRDFs in USD pipelines.

Fit an analytic model to a measured BRDF, edit the fitted parameters, and carry the edit into the
measured data itself: the change from ``rho(p_fit)`` to ``rho(p_edit)`` transferred onto every
measured coefficient (:mod:`brdf_usd.edit.transfer`; Tsirikoglou et al. 2016, "Differential
appearance editing for measured BRDFs", SIGGRAPH 2016 talk).

On a measured-like MERL table built here (:mod:`brdf_usd.measured.synthetic`; a real file loads
the same way):

>>> import tempfile
>>> from pathlib import Path
>>> import numpy as np
>>> import brdf_usd
>>> from brdf_usd.measured.synthetic import synthetic_merl
>>> table, truth = synthetic_merl(seed=1, preset="gold")
>>> tmp = tempfile.TemporaryDirectory()
>>> m = brdf_usd.load(table.save(Path(tmp.name) / "gold.binary"))  # format from the content
>>> m.format
'merl'
>>> f = brdf_usd.fit(m, model="ggx", metric="log")
>>> round(f.params["roughness"], 2), truth["roughness"]
(0.28, 0.28)
>>> e = brdf_usd.edit(m, f, {"roughness": 0.2})                    # transfer="auto"
>>> e.save(Path(tmp.name) / "gold_sharper.binary").name            # atomic; source kept
'gold_sharper.binary'
>>> n = np.array([0.0, 0.0, 1.0])
>>> bool(np.all(e.evaluate(n, n) > m.evaluate(n, n)))              # a sharper highlight
True
>>> tmp.cleanup()

Importing the package registers the ``usdBrdf`` codeless USD schemas with USD's plugin registry
(before anything builds the schema registry) when USD is there: at once where ``pxr`` is loaded,
else when it first is. Heavy modules load lazily; the
numeric core needs numpy, scipy and numba only, and USD, the previews, the editor
and Pyblish come with extras (:mod:`brdf_usd._extras` names the missing one). Diagnostics go to
the ``brdf_usd`` logger (a ``NullHandler`` here: the application decides where they go).
"""

from __future__ import annotations

import logging
from importlib import import_module
from typing import TYPE_CHECKING

from .errors import BrdfUsdError

__version__ = "0.1.0"

# A library logs and lets the application (the CLI, a DCC) decide where the records go.
logging.getLogger(__name__).addHandler(logging.NullHandler())


def _register_schemas() -> None:
    """Register the schemas with USD before anything can build its schema registry: now if
    ``pxr`` is loaded, else as soon as it is (:mod:`brdf_usd._imports`), so that processes that
    never open a stage do not pay for loading USD. Without the ``usd`` extra (a numeric-core
    install) that never happens, and the USD commands name the extra when used. A broken
    install is a warning here (``usdbrdf env`` says so; opening a stage asks again)."""
    from ._imports import when_imported

    def register() -> None:
        from .errors import InstallError
        from .usd.schema import register

        try:
            register()
        except InstallError as exc:
            logging.getLogger(__name__).warning("%s", exc)

    when_imported("pxr", register)


_register_schemas()


def _set_up_numba() -> None:
    """When numba first loads: a corrupt or unwritable kernel cache is a miss with a warning,
    never an error (:mod:`brdf_usd._kernel_cache`), and its CPU target starts without
    importing ``scipy.linalg`` (:mod:`brdf_usd._blas_probe`)."""
    from ._blas_probe import skip_probe
    from ._imports import when_imported
    from ._kernel_cache import harden

    when_imported("numba", harden)
    when_imported("numba", skip_probe)


_set_up_numba()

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
