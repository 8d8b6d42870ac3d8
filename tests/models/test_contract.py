"""The contract every analytic model keeps, checked for each model of MODELS and for Lambert:
reference values, reciprocity, broadcasting over leading dimensions, non-finite and
below-horizon directions, and the linear structure the fit solves through."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from brdf_usd.models import LAMBERT, MODELS

from . import abc_published, direction, upper_directions, vector_cases

#: Parameter sets per model, chosen to span each model's range (smooth to rough, grey to
#: saturated, published fits at the extremes for ABC).
PARAMS = {
    "ggx": [
        {"diffuse": (0.2, 0.1, 0.05), "specular": (0.9, 0.5, 0.2), "roughness": 0.35},
        {"diffuse": 0.0, "specular": 0.04, "roughness": 0.01},
        {"diffuse": (0.5, 0.6, 0.7), "specular": (0.3, 0.2, 0.1), "roughness": 1.0},
    ],
    "ashikhmin_shirley": [
        {"diffuse": (0.3, 0.2, 0.1), "specular": 0.05, "exponent": 80.0},
        {"diffuse": (0.05, 0.5, 0.9), "specular": (0.8, 0.6, 0.3), "exponent": 1.0},
        {"diffuse": 0.5, "specular": (1.0, 0.0, 0.5), "exponent": 1e5},
    ],
    "abc": [abc_published(n) for n in ("gold-metallic-paint", "steel", "white-fabric2")],
    "lambert": [{"diffuse": (0.8, 0.4, 0.1)}],
}

ALL = {**MODELS, "lambert": LAMBERT}
CASES = [
    pytest.param(ALL[name], p, id=f"{name}-{i}")
    for name, sets in PARAMS.items()
    for i, p in enumerate(sets)
]


def test_every_model_has_parameter_sets():
    assert set(PARAMS) == set(ALL)


@pytest.mark.parametrize("name", list(MODELS))
def test_values_match_reference_vectors(vectors, name):
    # Lambert has no reference vectors: its value, diffuse / pi, is checked in test_lambert.
    cases = vector_cases(vectors, name)
    assert cases, f"no reference vectors for {name}"
    for case in cases:
        rho = MODELS[name].evaluate(case["params"], np.array(case["wi"]), np.array(case["wo"]))
        np.testing.assert_allclose(rho, case["rho"], rtol=1e-9, atol=0)


@pytest.mark.parametrize(("model", "params"), CASES)
def test_reciprocity(model, params):
    wi, wo = upper_directions(500, 1), upper_directions(500, 2)
    a, b = model.evaluate(params, wi, wo), model.evaluate(params, wo, wi)
    assert np.count_nonzero(a) > a.size // 2  # not trivially zero
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)


@pytest.mark.parametrize(("model", "params"), CASES)
def test_broadcasting_over_leading_dimensions(model, params):
    wi = upper_directions(24, 3).reshape(2, 3, 4, 3)
    wo = upper_directions(24, 4).reshape(2, 3, 4, 3)
    out = model.evaluate(params, wi, wo)
    assert out.shape == (2, 3, 4, 3)
    flat = model.evaluate(params, wi.reshape(-1, 3), wo.reshape(-1, 3))
    np.testing.assert_array_equal(out.reshape(-1, 3), flat)
    # One incident direction against many outgoing ones, and a single pair.
    many = model.evaluate(params, wi[0, 0, 0], wo)
    assert many.shape == (2, 3, 4, 3)
    np.testing.assert_array_equal(many[1, 2, 3], model.evaluate(params, wi[0, 0, 0], wo[1, 2, 3]))
    assert model.evaluate(params, wi[0, 0, 0], wo[0, 0, 0]).shape == (3,)
    basis, offset = model.linear_basis(params, wi, wo)
    assert basis.shape[:-1] == (2, 3, 4)
    assert np.broadcast_shapes(np.shape(offset), (2, 3, 4)) == (2, 3, 4)


@pytest.mark.parametrize(("model", "params"), CASES)
def test_non_finite_directions_give_nan_or_zero_without_warnings(model, params):
    """A direction with a NaN or inf component: no exception, NaN or 0 in every channel."""
    good = direction(30.0, 10.0)
    bad = np.array(
        [[np.nan, 0, 1], [0, 0, np.nan], [np.inf, 0, 1], [0, 0, np.inf], [0, 0, -np.inf]]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning either
        outs = [model.evaluate(params, bad, good), model.evaluate(params, good, bad)]
    for out in outs:
        assert out.shape == (5, 3)
        assert np.all(np.isnan(out) | (out == 0.0)), out


@pytest.mark.parametrize(("model", "params"), CASES)
def test_zero_at_and_below_the_horizon(model, params):
    up = upper_directions(50, 5)
    down = up * np.array([1.0, 1.0, -1.0])
    grazing = up.copy()
    grazing[:, 2] = 0.0
    for wi, wo in ((up, down), (down, up), (down, down), (grazing, up), (up, grazing)):
        np.testing.assert_array_equal(model.evaluate(params, wi, wo), 0.0)


@pytest.mark.parametrize(("model", "params"), CASES)
def test_linear_basis_reproduces_the_model(model, params):
    wi, wo = upper_directions(300, 7), upper_directions(300, 8)
    p = model.check(params)
    basis, offset = model.linear_basis(p, wi, wo)
    x = model.to_linear(p)
    assert x.shape == (basis.shape[-1], 3)
    offset = np.asarray(offset)
    offset = offset[..., None] if offset.ndim == basis.ndim - 1 else offset
    rho = np.einsum("nk,kc->nc", basis, x) + offset
    np.testing.assert_allclose(rho, model.evaluate(p, wi, wo), rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize(("model", "params"), CASES)
def test_linear_round_trip(model, params):
    p = model.check(params)
    back = model.from_linear(p, model.to_linear(p))
    for name in model.names:
        np.testing.assert_allclose(back[name], p[name], rtol=1e-12, atol=1e-15)
