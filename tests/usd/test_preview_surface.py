"""The UsdPreviewSurface fallback's workflow, chosen from the fit (brdf_usd.usd.fallbacks).

References are hand-worked: UsdPreviewSurface's metallic workflow takes F0 = diffuseColor at
metallic 1, and F0 = ((1 - ior) / (1 + ior))^2 from ior at metallic 0 (the UsdPreviewSurface
specification); the specular workflow takes diffuseColor and specularColor as they are.
"""

from __future__ import annotations

import pytest

from brdf_usd.usd.fallbacks import METALLIC_TOLERANCE, preview_inputs


def _f0_from_ior(ior: float) -> float:
    return ((1.0 - ior) / (1.0 + ior)) ** 2


def test_a_conductor_takes_the_metallic_workflow_with_f0_as_base_colour():
    gold = preview_inputs({"diffuse": (0.01, 0.008, 0.0), "specular": (0.95, 0.64, 0.32),
                           "roughness": 0.3})
    assert gold == {"useSpecularWorkflow": 0, "metallic": 1.0,
                    "diffuseColor": (0.95, 0.64, 0.32), "roughness": 0.3}


def test_a_dielectric_with_grey_f0_takes_the_metallic_workflow_with_its_ior():
    plastic = preview_inputs({"diffuse": (0.5, 0.05, 0.04), "specular": (0.05, 0.045, 0.04),
                              "roughness": 0.2})
    assert plastic["useSpecularWorkflow"] == 0 and plastic["metallic"] == 0.0
    assert plastic["diffuseColor"] == (0.5, 0.05, 0.04)
    assert _f0_from_ior(plastic["ior"]) == pytest.approx(0.045, rel=1e-9)  # the grey F0


def test_a_coloured_f0_over_a_diffuse_base_keeps_the_specular_workflow():
    fb = {"diffuse": (0.3, 0.3, 0.6), "specular": (0.25, 0.12, 0.05), "roughness": 0.4}
    assert preview_inputs(fb) == {"useSpecularWorkflow": 1, "diffuseColor": (0.3, 0.3, 0.6),
                                  "specularColor": (0.25, 0.12, 0.05), "roughness": 0.4}


def test_the_tolerance_is_the_boundary():
    below = METALLIC_TOLERANCE * 0.99
    metal = {"diffuse": (below, 0, 0), "specular": (0.9, 0.5, 0.2), "roughness": 0.1}
    assert preview_inputs(metal)["useSpecularWorkflow"] == 0
    metal["diffuse"] = (METALLIC_TOLERANCE * 1.01, 0, 0)
    assert preview_inputs(metal)["useSpecularWorkflow"] == 1


def test_out_of_range_colours_are_clipped_not_passed_on():
    out = preview_inputs({"diffuse": (0, 0, 0), "specular": (1.2, 0.7, -0.1), "roughness": 0.5})
    assert out["diffuseColor"] == (1.0, 0.7, 0.0)
