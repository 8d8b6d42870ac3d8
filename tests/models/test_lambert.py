"""Lambert: rho = diffuse / pi above the horizon."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.models import LAMBERT
from brdf_usd.physics import model_albedo

from . import (
    check_below_horizon,
    check_broadcasting,
    check_linear_basis,
    check_linear_round_trip,
    check_reciprocity,
    direction,
    upper_directions,
)

PARAMS = {"diffuse": (0.8, 0.4, 0.1)}


def test_value_is_diffuse_over_pi_everywhere_above_the_horizon():
    rho = LAMBERT.evaluate(PARAMS, upper_directions(100, 0), upper_directions(100, 1))
    np.testing.assert_allclose(rho, np.broadcast_to([0.8 / np.pi, 0.4 / np.pi, 0.1 / np.pi],
                                                    rho.shape), rtol=1e-15)


def test_white_furnace_albedo_is_the_diffuse_colour():
    albedo = model_albedo(LAMBERT, PARAMS, np.radians([0.0, 30.0, 60.0, 85.0]))
    np.testing.assert_allclose(albedo, np.broadcast_to(PARAMS["diffuse"], albedo.shape), rtol=1e-12)


def test_symmetry_shapes_and_horizon():
    check_reciprocity(LAMBERT, PARAMS)
    check_broadcasting(LAMBERT, PARAMS)
    check_below_horizon(LAMBERT, PARAMS)


def test_linear_structure():
    check_linear_basis(LAMBERT, PARAMS)
    check_linear_round_trip(LAMBERT, PARAMS)




@pytest.mark.parametrize(
    "bad",
    [
        [0.0, 0.0, np.nan],
        [0.0, 0.0, -np.inf],
        [np.nan, 0.0, 1.0],
        [np.inf, 0.0, 1.0],
    ],
)
def test_non_finite_direction_gives_nan_or_zero(bad):
    out = LAMBERT.evaluate(PARAMS, np.array(bad), direction(20.0))
    assert np.all(np.isnan(out) | (out == 0.0)), out
