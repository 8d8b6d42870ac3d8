"""Checks shared by the per-model tests: each is a plain function taking a model and params."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from brdf_usd.measured.coordinates import spherical_to_direction


def vector_cases(vectors: Path, model: str) -> list[dict]:
    """The reference cases of ``model`` in ../shared/data/vectors/models.json."""
    cases = json.loads((vectors / "models.json").read_text())["cases"]
    return [c for c in cases if c["model"] == model]


def upper_directions(n: int, seed: int, max_deg: float = 89.0) -> np.ndarray:
    """n random unit directions above the horizon (theta <= max_deg), (n, 3)."""
    rng = np.random.default_rng(seed)
    cos_t = rng.uniform(np.cos(np.radians(max_deg)), 1.0, n)
    return spherical_to_direction(np.arccos(cos_t), rng.uniform(-np.pi, np.pi, n))


def direction(theta_deg: float, phi_deg: float = 0.0) -> np.ndarray:
    return spherical_to_direction(np.radians(theta_deg), np.radians(phi_deg))


def check_reciprocity(model, params, seed=1):
    wi, wo = upper_directions(500, seed), upper_directions(500, seed + 1)
    a, b = model.evaluate(params, wi, wo), model.evaluate(params, wo, wi)
    assert np.count_nonzero(a) > a.size // 2  # not trivially zero
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)


def check_broadcasting(model, params):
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


def check_non_finite(model, params):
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


def check_below_horizon(model, params):
    up = upper_directions(50, 5)
    down = up * np.array([1.0, 1.0, -1.0])
    grazing = up.copy()
    grazing[:, 2] = 0.0
    for wi, wo in ((up, down), (down, up), (down, down), (grazing, up), (up, grazing)):
        np.testing.assert_array_equal(model.evaluate(params, wi, wo), 0.0)


def check_linear_basis(model, params):
    wi, wo = upper_directions(300, 7), upper_directions(300, 8)
    p = model.check(params)
    basis, offset = model.linear_basis(p, wi, wo)
    x = model.to_linear(p)
    assert x.shape == (basis.shape[-1], 3)
    offset = np.asarray(offset)
    offset = offset[..., None] if offset.ndim == basis.ndim - 1 else offset
    rho = np.einsum("nk,kc->nc", basis, x) + offset
    np.testing.assert_allclose(rho, model.evaluate(p, wi, wo), rtol=1e-12, atol=1e-300)


def check_linear_round_trip(model, params):
    p = model.check(params)
    back = model.from_linear(p, model.to_linear(p))
    for name in model.names:
        np.testing.assert_allclose(back[name], p[name], rtol=1e-12, atol=1e-15)
