"""The examples in the docstrings of the public fronts run, on data they build themselves."""

from __future__ import annotations

import doctest
import importlib

import pytest


def _transfer_module() -> str:
    for name in ("brdf_usd.edit.transfer", "brdf_usd.transfer"):
        try:
            importlib.import_module(name)
        except ImportError:
            continue
        return name
    raise AssertionError("no brdf_usd transfer module")


#: Module -> whether it must hold examples (the transfer formulas have none yet).
FRONTS = {"brdf_usd": True, "brdf_usd.physics": True, _transfer_module(): False}


@pytest.mark.parametrize("name", list(FRONTS))
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS, report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
    if FRONTS[name]:
        assert result.attempted > 0, f"{name} has no docstring examples"
    assert "+SKIP" not in (module.__doc__ or ""), f"{name}: examples are skipped, not run"
