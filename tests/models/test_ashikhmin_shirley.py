"""Ashikhmin-Shirley 2000, isotropic, with its coupled diffuse term (the contract every model
keeps is in test_contract)."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd import MODELS
from brdf_usd.errors import ParameterValueError
from brdf_usd.physics import model_albedo

from . import direction, upper_directions

AS = MODELS["ashikhmin_shirley"]

def test_normal_incidence_by_hand():
    # wi = wo = n: cos_h = h.k = max(cos) = 1, F = Rs, diffuse factors (1 - (1/2)^5)^2.
    rd, rs, n = np.array([0.6, 0.3, 0.1]), np.array([0.05, 0.2, 0.5]), 30.0
    z = np.array([0.0, 0.0, 1.0])
    rho = AS.evaluate({"diffuse": rd, "specular": rs, "exponent": n}, z, z)
    want = (n + 1) / (8 * np.pi) * rs + 28 / (23 * np.pi) * rd * (1 - rs) * (31 / 32) ** 2
    np.testing.assert_allclose(rho, want, rtol=1e-13)


def test_retro_reflection_at_sixty_degrees_by_hand():
    # wi = wo at 60 degrees: h = wi, cos_h = 1/2, h.k = 1 (F = Rs), max(cos) = 1/2.
    w = direction(60.0, 40.0)
    rd, rs, n = 0.4, 0.1, 2.0
    spec = (n + 1) / (8 * np.pi) * 0.5**n / (1.0 * 0.5) * rs
    diff = 28 / (23 * np.pi) * rd * (1 - rs) * (1 - (1 - 0.25) ** 5) ** 2
    rho = AS.evaluate({"diffuse": rd, "specular": rs, "exponent": n}, w, w)
    np.testing.assert_allclose(rho, [spec + diff] * 3, rtol=1e-13)


def test_linear_unknowns_are_coupled_diffuse_and_specular():
    p = AS.check({"diffuse": (0.5, 0.4, 0.2), "specular": (0.2, 0.5, 0.0)})
    np.testing.assert_allclose(AS.to_linear(p), [[0.4, 0.2, 0.2], [0.2, 0.5, 0.0]], rtol=1e-15)
    # x = [Rd (1 - Rs), Rs] -> Rd = x0 / (1 - Rs).
    back = AS.from_linear(p, np.array([[0.3, 0.1, 0.0], [0.25, 0.5, 0.9]]))
    np.testing.assert_allclose(back["diffuse"], [0.4, 0.2, 0.0], rtol=1e-14)
    np.testing.assert_allclose(back["specular"], [0.25, 0.5, 0.9], rtol=1e-15)
    assert back["exponent"] == p["exponent"]


def test_from_linear_with_full_specular_keeps_the_diffuse():
    # Rs = 1 cancels the diffuse term: Rd cannot be recovered and keeps its given value.
    p = AS.check({"diffuse": (0.5, 0.4, 0.2), "specular": (1.0, 0.5, 1.0)})
    back = AS.from_linear(p, AS.to_linear(p))
    assert back["diffuse"] == p["diffuse"]
    x = np.array([[0.0, 0.2, 0.0], [1.0, 0.5, 1.0]])
    assert np.all(np.isfinite(AS.from_linear(p, x)["diffuse"]))


def test_white_furnace():
    theta = np.radians(np.arange(0.0, 86.0, 5.0))
    # The coupled diffuse term alone at Rd = 1 stays below 1 (28/23 normalization).
    diffuse = model_albedo(AS, {"diffuse": 1.0, "specular": 0.0, "exponent": 10.0}, theta)
    assert np.all(diffuse <= 1.0)
    assert diffuse.max() > 0.9
    for exponent in (10.0, 1e3, 1e5):
        for rd, rs in ((0.0, 1.0), (0.8, 0.05), (1.0, 0.3)):
            p = {"diffuse": rd, "specular": rs, "exponent": exponent}
            albedo = model_albedo(AS, p, theta)
            assert np.all(albedo <= 1.0 + 1e-3), (p, albedo.max())


def test_sharper_lobes_concentrate_around_the_mirror_direction():
    p = {"diffuse": 0.0, "specular": 0.5}
    wi, mirror, off = direction(40.0, 0.0), direction(40.0, 180.0), direction(45.0, 180.0)
    soft = AS.evaluate({**p, "exponent": 10.0}, wi, np.stack([mirror, off]))[:, 0]
    sharp = AS.evaluate({**p, "exponent": 1e4}, wi, np.stack([mirror, off]))[:, 0]
    assert sharp[0] > soft[0] and sharp[1] < soft[1]


@pytest.mark.parametrize("value", [0.5, 2e5, np.nan])
def test_exponent_out_of_bounds(value):
    with pytest.raises(ParameterValueError, match="exponent"):
        AS.evaluate({"exponent": value}, upper_directions(2, 0), upper_directions(2, 1))
