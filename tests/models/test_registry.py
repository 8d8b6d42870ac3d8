"""The model registry and the parameter checks every model shares."""

from __future__ import annotations

import numpy as np
import pytest

import brdf_usd
from brdf_usd.errors import (
    BrdfUsdError,
    ParameterValueError,
    UnknownModelError,
    UnknownParameterError,
)
from brdf_usd.models import LAMBERT, MODELS

NAMES = ("ggx", "ashikhmin_shirley", "abc")


def test_registry_holds_the_three_models_with_their_parameters():
    assert tuple(brdf_usd.MODELS) == NAMES
    assert brdf_usd.MODELS is MODELS
    assert MODELS["ggx"].names == ("diffuse", "specular", "roughness")
    assert MODELS["ashikhmin_shirley"].names == ("diffuse", "specular", "exponent")
    assert MODELS["abc"].names == ("diffuse", "A", "B", "C", "ior")
    for name in NAMES:
        assert MODELS[name].name == name


def test_unknown_model_lists_the_valid_names():
    with pytest.raises(UnknownModelError) as err:
        MODELS["phong"]
    for name in NAMES:
        assert repr(name) in str(err.value)
    assert "phong" in str(err.value)
    assert isinstance(err.value, BrdfUsdError)


@pytest.mark.parametrize("name", NAMES)
def test_unknown_parameter_lists_the_valid_names(name):
    model = MODELS[name]
    with pytest.raises(UnknownParameterError) as err:
        model.check({"shininess": 1.0})
    for p in model.names:
        assert repr(p) in str(err.value)
    assert name in str(err.value)


@pytest.mark.parametrize("name", NAMES)
def test_defaults_are_within_bounds_and_evaluate(name):
    model = MODELS[name]
    p = model.check()
    assert set(p) == set(model.names)
    for spec in model.parameters:
        lo, hi = spec.bounds
        assert np.all(lo <= np.asarray(p[spec.name])) and np.all(np.asarray(p[spec.name]) <= hi)
        assert spec.space in {"linear", "log", "perceptual"}
        assert (spec.space == "perceptual") == (spec.kind == "colour")
        assert spec.doc
        if spec.space == "log":
            assert lo > 0, spec.name
    z = np.array([0.0, 0.0, 1.0])
    assert np.all(model.evaluate({}, z, z) > 0)


@pytest.mark.parametrize("name", NAMES)
def test_out_of_bounds_and_malformed_values_name_the_parameter(name):
    model = MODELS[name]
    for spec in model.parameters:
        lo, hi = spec.bounds
        for bad in (hi * 2 + 1, lo - 1, float("nan"), "red"):
            with pytest.raises(ParameterValueError, match=spec.name) as err:
                model.check({spec.name: bad})
            if isinstance(bad, float) and np.isfinite(bad):
                assert str(hi) in str(err.value) and str(lo) in str(err.value)
        if spec.kind == "colour":
            with pytest.raises(ParameterValueError, match="3 floats"):
                model.check({spec.name: (0.1, 0.2)})
            assert model.check({spec.name: lo})[spec.name] == (lo, lo, lo)


def test_check_layers_params_over_base_over_defaults():
    model = MODELS["ashikhmin_shirley"]
    p = model.check({"exponent": 20.0}, base={"exponent": 5.0, "specular": 0.5})
    assert p["exponent"] == 20.0 and p["specular"] == (0.5, 0.5, 0.5)
    assert p["diffuse"] == model.parameter("diffuse").default


def test_lambert_is_available_but_not_in_the_fitted_registry():
    assert LAMBERT.names == ("diffuse",)
    assert "lambert" not in tuple(MODELS)


def test_membership_and_get_answer_without_raising():
    assert "ggx" in MODELS
    assert "phong" not in MODELS
    assert MODELS.get("phong") is None
