"""The measured-like generator: exact GGX when its extras are off, deterministic, with holes."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.errors import ParameterValueError
from brdf_usd.measured.merl import N_BINS
from brdf_usd.measured.synthetic import SYNTHETIC_MATERIALS, synthetic_merl
from brdf_usd.models import MODELS

PLAIN = {"coat": 0.0, "retro": False, "noise": 0.0, "holes": 0.0, "grazing_deg": 90.0}


def test_without_extras_it_is_ggx_plus_lambert():
    truth = {"diffuse": (0.2, 0.3, 0.4), "specular": (0.9, 0.5, 0.1), "roughness": 0.4}
    table, used = synthetic_merl(**truth, **PLAIN)
    wi, wo = table.directions
    expected = MODELS["ggx"].evaluate(truth, wi, wo)
    ok = table.valid[:, 0]
    np.testing.assert_allclose(table.samples[ok], expected[ok], rtol=1e-12, atol=1e-15)
    assert used["roughness"] == 0.4


def test_deterministic_noise_and_holes():
    a, _ = synthetic_merl(seed=3, noise=0.02, holes=0.01)
    b, _ = synthetic_merl(seed=3, noise=0.02, holes=0.01)
    assert a.to_bytes() == b.to_bytes()
    plain, _ = synthetic_merl(seed=3, noise=0.0, holes=0.0)
    both = a.valid[:, 0] & plain.valid[:, 0] & (plain.samples[:, 0] > 0)
    ratio = np.log(a.samples[both, 0] / plain.samples[both, 0])
    assert ratio.std() == pytest.approx(0.02, rel=0.05)
    holes = plain.valid[:, 0] & ~a.valid[:, 0]
    assert holes.sum() / plain.valid[:, 0].sum() == pytest.approx(0.01, rel=0.1)
    assert np.all(a.raw[:, ~a.valid[:, 0]] == -1.0)


def test_grazing_bins_are_unmeasured():
    table, _ = synthetic_merl(grazing_deg=80.0)
    wi, wo = table.directions
    cut = np.cos(np.radians(80.0))
    assert not table.valid[(wi[:, 2] < cut) | (wo[:, 2] < cut)].any()
    assert table.coefficients.shape == (N_BINS, 3)


@pytest.mark.parametrize("name", sorted(SYNTHETIC_MATERIALS))
def test_presets_are_plausible(name):
    table, _ = synthetic_merl(preset=name)
    s = table.samples
    assert np.nanmin(s) >= 0 and np.isfinite(np.nanmax(s))


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(ParameterValueError, match="gold"):
        synthetic_merl(preset="unobtainium")
