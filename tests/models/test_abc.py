"""ABC microfacet model (Löw et al. 2012) in the paper's parameterization (the contract every
model keeps is in test_contract)."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd import MODELS
from brdf_usd.errors import ParameterValueError
from brdf_usd.models.abc import dielectric_fresnel
from brdf_usd.physics import model_albedo

from . import ABC_PUBLISHED, abc_published, direction, upper_directions

ABC = MODELS["abc"]


def test_every_published_extreme_fit_is_within_bounds():
    for name in ABC_PUBLISHED:
        p = ABC.check(abc_published(name))
        rho = ABC.evaluate(p, upper_directions(50, 0), upper_directions(50, 1))
        assert np.all(np.isfinite(rho)) and np.all(rho >= 0), name


def test_normal_incidence_by_hand():
    # wi = wo = n: cos_h = 1 so D = A, G = min(1, 2) = 1, F = ((ior - 1) / (ior + 1))^2.
    kd, a, ior = np.array([0.2, 0.1, 0.05]), np.array([2.0, 1.0, 0.5]), 1.5
    z = np.array([0.0, 0.0, 1.0])
    rho = ABC.evaluate({"diffuse": kd, "A": a, "B": 40.0, "C": 1.2, "ior": ior}, z, z)
    np.testing.assert_allclose(rho, kd / np.pi + a * 0.04 / np.pi, rtol=1e-13)


def test_retro_reflection_at_sixty_degrees_by_hand():
    # wi = wo at 60 degrees: h = wi, cos_h = 1/2, wi.h = 1, G = min(1, 2 * 0.5 * 0.5 / 1) = 1/2.
    w = direction(60.0, -70.0)
    b, c, ior = 10.0, 2.0, 2.0
    d = 1.0 / (1 + b * 0.5) ** c
    f = (1 / 3) ** 2
    want = 0.1 / np.pi + 3.0 * f * d * 0.5 / (np.pi * 0.25)
    rho = ABC.evaluate({"diffuse": 0.1, "A": 3.0, "B": b, "C": c, "ior": ior}, w, w)
    np.testing.assert_allclose(rho, [want] * 3, rtol=1e-13)


def test_dielectric_fresnel_limits():
    # Normal incidence ((n - 1) / (n + 1))^2, grazing 1, no contrast (ior 1) nothing.
    np.testing.assert_allclose(dielectric_fresnel(np.array(1.0), 1.5), 0.04, rtol=1e-14)
    np.testing.assert_allclose(dielectric_fresnel(np.array(0.0), 1.5), 1.0, rtol=1e-14)
    np.testing.assert_array_equal(dielectric_fresnel(np.linspace(0, 1, 5), 1.0), 0.0)
    f = dielectric_fresnel(np.linspace(0.0, 1.0, 101), 1.5)
    assert np.all(np.diff(f) < 0)  # decreasing from grazing to normal incidence


@pytest.mark.parametrize("name", ["gold-metallic-paint", "steel", "white-fabric2"])
def test_linear_basis_has_no_offset_and_a_lambert_column(name):
    # The linear unknowns are x = [kD, A]: no offset, and the kD column is 1 / pi.
    params = abc_published(name)
    basis, offset = ABC.linear_basis(params, upper_directions(10, 0), upper_directions(10, 1))
    np.testing.assert_array_equal(offset, 0.0)
    np.testing.assert_allclose(basis[:, 0], 1 / np.pi, rtol=1e-15)


@pytest.mark.parametrize("name", ["gold-metallic-paint", "chrome-steel", "orange-paint"])
def test_white_furnace_of_published_fits(name):
    albedo = model_albedo(ABC, abc_published(name), np.radians(np.arange(0.0, 86.0, 5.0)))
    assert np.all(albedo <= 1.0) and np.all(albedo > 0.0), albedo.max()


@pytest.mark.parametrize(
    ("name", "value"), [("B", 0.0), ("B", 1e9), ("C", 20.0), ("ior", 0.5), ("ior", 150.0),
                        ("A", -1.0)],
)
def test_out_of_bounds(name, value):
    with pytest.raises(ParameterValueError, match=name):
        ABC.check({name: value})
