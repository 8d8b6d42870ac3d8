"""ABC microfacet model (Löw et al. 2012) in the paper's parameterization."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd import MODELS
from brdf_usd.errors import ParameterValueError
from brdf_usd.models.abc import dielectric_fresnel
from brdf_usd.physics import model_albedo

from . import (
    check_below_horizon,
    check_broadcasting,
    check_linear_basis,
    check_linear_round_trip,
    check_non_finite,
    check_reciprocity,
    direction,
    upper_directions,
    vector_cases,
)

ABC = MODELS["abc"]

#: Löw et al.'s published ABC-microfacet fits of MERL materials (kD, A, B, C, ior), chosen to
#: span the extremes of the 100 fits: largest A (steel), smallest and largest B (orange-paint,
#: red-fabric2), smallest and largest C (white-fabric2, special-walnut-224), ior near 1 and 100.
PUBLISHED = {
    "gold-metallic-paint": ((0.009164, 0.005649, 0.000424), (1.685630, 1.147257, 0.418757),
                            53.738525, 1.511730, 9.031934),
    "steel": ((0.006151, 0.008683, 0.011281), (5709.654297, 4641.991211, 4419.819824),
              234651.921875, 1.401774, 2.658189),
    "orange-paint": ((0.407889, 0.131526, 0.003770), (0.451945, 0.373510, 0.347662),
                     11.196602, 1.972428, 1.887030),
    "red-fabric2": ((0.116616, 0.012705, 0.002205), (0.586502, 0.141217, 0.134042),
                    8092575.0, 0.084146, 1.976978),
    "white-fabric2": ((0.074490, 0.068798, 0.080224), (0.078094, 0.081885, 0.083064),
                      6166446.0, 0.023514, 2.997413),
    "special-walnut-224": ((0.008121, 0.004822, 0.003478), (0.704096, 0.693490, 0.676845),
                           15.779606, 2.668091, 1.883156),
    "white-fabric": ((0.331064, 0.233945, 0.160661), (3.545784, 3.587269, 3.573341),
                     18457.023438, 0.103981, 1.039433),
    "chrome-steel": ((0.006340, 0.008416, 0.009893), (795.266418, 629.395203, 620.750549),
                     122360.4375, 1.486198, 99.999619),
}


def published(name: str) -> dict:
    kd, a, b, c, ior = PUBLISHED[name]
    return {"diffuse": kd, "A": a, "B": b, "C": c, "ior": ior}


PARAMS = [published("gold-metallic-paint"), published("steel"), published("white-fabric2")]


def test_values_match_reference_vectors(vectors):
    cases = vector_cases(vectors, "abc")
    assert cases
    for case in cases:
        rho = ABC.evaluate(case["params"], np.array(case["wi"]), np.array(case["wo"]))
        np.testing.assert_allclose(rho, case["rho"], rtol=1e-9, atol=0)


def test_every_published_extreme_fit_is_within_bounds():
    for name in PUBLISHED:
        p = ABC.check(published(name))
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


@pytest.mark.parametrize("params", PARAMS)
def test_symmetry_shapes_horizon_and_non_finite(params):
    check_reciprocity(ABC, params)
    check_broadcasting(ABC, params)
    check_below_horizon(ABC, params)
    check_non_finite(ABC, params)


@pytest.mark.parametrize("params", PARAMS)
def test_linear_structure(params):
    check_linear_basis(ABC, params)
    check_linear_round_trip(ABC, params)
    basis, offset = ABC.linear_basis(params, upper_directions(10, 0), upper_directions(10, 1))
    np.testing.assert_array_equal(offset, 0.0)
    np.testing.assert_allclose(basis[:, 0], 1 / np.pi, rtol=1e-15)


@pytest.mark.parametrize("name", ["gold-metallic-paint", "chrome-steel", "orange-paint"])
def test_white_furnace_of_published_fits(name):
    albedo = model_albedo(ABC, published(name), np.radians(np.arange(0.0, 86.0, 5.0)))
    assert np.all(albedo <= 1.0) and np.all(albedo > 0.0), albedo.max()


@pytest.mark.parametrize(
    ("name", "value"), [("B", 0.0), ("B", 1e9), ("C", 20.0), ("ior", 0.5), ("ior", 150.0),
                        ("A", -1.0)],
)
def test_out_of_bounds(name, value):
    with pytest.raises(ParameterValueError, match=name):
        ABC.check({name: value})
