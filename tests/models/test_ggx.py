"""GGX (Walter et al. 2007, separable Smith) + Lambert diffuse, against the paper's values
(the contract every model keeps is in test_contract)."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd import MODELS
from brdf_usd.physics import model_albedo

from . import direction

GGX = MODELS["ggx"]

def test_normal_incidence_and_reflection_by_hand():
    # wi = wo = n: h = n, D = 1 / (pi alpha^2), G1(1) = 1, F = F0.
    d, f0, roughness = np.array([0.3, 0.2, 0.1]), np.array([0.9, 0.5, 0.2]), 0.5
    alpha = roughness**2
    n = np.array([0.0, 0.0, 1.0])
    rho = GGX.evaluate({"diffuse": d, "specular": f0, "roughness": roughness}, n, n)
    np.testing.assert_allclose(rho, d / np.pi + f0 / (4 * np.pi * alpha**2), rtol=1e-13)


def test_mirror_pair_at_sixty_degrees_by_hand():
    # wi at 60 degrees, wo its mirror: h = n, cos_d = 1/2, G1(1/2) by its formula.
    wi, wo = direction(60.0, 0.0), direction(60.0, 180.0)
    roughness, f0 = 0.6, 0.04
    a = roughness**2
    g1 = 2 * 0.5 / (0.5 + np.sqrt(a * a + (1 - a * a) * 0.25))
    f = f0 + (1 - f0) * 0.5**5
    want = f * (1 / (np.pi * a * a)) * g1 * g1 / (4 * 0.25)
    rho = GGX.evaluate({"diffuse": 0.0, "specular": f0, "roughness": roughness}, wi, wo)
    np.testing.assert_allclose(rho, [want] * 3, rtol=1e-13)


@pytest.mark.parametrize("roughness", [0.05, 0.3, 1.0])
def test_white_furnace_metal_reflects_at_most_all(roughness):
    # specular = 1, no diffuse: a perfect conductor; separable Smith masking only loses energy.
    theta = np.radians(np.arange(0.0, 86.0, 5.0))
    albedo = model_albedo(GGX, {"diffuse": 0.0, "specular": 1.0, "roughness": roughness}, theta)
    assert np.all(albedo <= 1.0 + 1e-3), albedo.max()
    assert albedo.min() > 0.2  # masking at alpha = 1 loses ~70 %, not everything


def test_smooth_albedo_is_the_fresnel_reflectance():
    # roughness 0.01 (alpha 1e-4) is a near mirror: the albedo is F(theta_i), G ~ 1.
    theta = np.radians([0.0, 30.0, 60.0, 75.0])
    albedo = model_albedo(GGX, {"diffuse": 0.0, "specular": 0.04, "roughness": 0.01}, theta)
    fresnel = 0.04 + 0.96 * (1 - np.cos(theta)) ** 5
    np.testing.assert_allclose(albedo[:, 0], fresnel, rtol=2e-3)
