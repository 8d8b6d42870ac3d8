"""Lambert: rho = diffuse / pi above the horizon (the contract every model keeps is in
test_contract)."""

from __future__ import annotations

import numpy as np

from brdf_usd.models import LAMBERT
from brdf_usd.physics import model_albedo

from . import upper_directions

PARAMS = {"diffuse": (0.8, 0.4, 0.1)}


def test_value_is_diffuse_over_pi_everywhere_above_the_horizon():
    rho = LAMBERT.evaluate(PARAMS, upper_directions(100, 0), upper_directions(100, 1))
    np.testing.assert_allclose(rho, np.broadcast_to([0.8 / np.pi, 0.4 / np.pi, 0.1 / np.pi],
                                                    rho.shape), rtol=1e-15)


def test_white_furnace_albedo_is_the_diffuse_colour():
    albedo = model_albedo(LAMBERT, PARAMS, np.radians([0.0, 30.0, 60.0, 85.0]))
    np.testing.assert_allclose(albedo, np.broadcast_to(PARAMS["diffuse"], albedo.shape), rtol=1e-12)
