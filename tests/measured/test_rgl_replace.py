"""The re-placement of an RGL lobe edit on real data: continuous in the edit, and the energy
of the edit itself (the transfer evaluated pointwise on the measurement).

The fit is chm_orange's GGX log fit as ``usdbrdf fit`` made it (written out here, so that a
better fit elsewhere does not move the sequence the issue measured); the edits are absolute
roughness values, as the issue gives them.
"""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.edit import edit
from brdf_usd.measured import load
from brdf_usd.models import resolve
from brdf_usd.physics import THETA_I, albedo, model_albedo

from ..conftest import need

#: chm_orange_rgb's GGX fit (log metric) and its log-metric error.
FIT = {"model": "ggx",
       "params": {"diffuse": (0.0380527058042831, 0.016021191570611923, 0.012026990573110427),
                  "specular": (0.9999999532461012, 0.10696167696076317, 0.030802498907835447),
                  "roughness": 0.08606396428031862},
       "errors": {"log": 0.03685952843788897}}
#: The issue's sequence: roughness 0.048 ... 0.043, steps of about 2%. Before the fix the
#: re-placed tables' max albedo was 1.009, 1.018, 1.005, 1.075, 0.990, 1.068.
SEQUENCE = (0.048, 0.047, 0.046, 0.045, 0.044, 0.043)
#: The largest relative change of the max albedo between two steps of the sequence.
STEP_TOLERANCE = 0.01


@pytest.fixture(scope="module")
def chm_orange(rgl_dir):
    return load(need(rgl_dir / "chm_orange_rgb.bsdf"))


def intended_albedo(measured, roughness: float, theta_i) -> np.ndarray:
    """Directional albedo (n, 3) the edit should have: the issue's energy statement angle by
    angle, ``A_T = A_c A_e / A_f`` for a lobe edit, with the measurement's albedo through its
    own reconstruction and the models' by quadrature (no table, no grid of the edit's)."""
    model = resolve("ggx")
    fit = model.check(FIT["params"])
    edited = model.check({"roughness": roughness}, fit)
    return (albedo(measured, theta_i) * model_albedo(model, edited, theta_i)
            / model_albedo(model, fit, theta_i))


@pytest.mark.slow
@pytest.mark.realdata
def test_chm_orange_roughness_steps_move_the_max_albedo_continuously(chm_orange):
    maxima = []
    for r in SEQUENCE:
        table = edit(chm_orange, FIT, {"roughness": r})  # re-placed for the edited lobe
        assert table.shape[0] > chm_orange.shape[0]
        maxima.append(float(albedo(table, THETA_I).max()))
    steps = np.abs(np.diff(maxima)) / np.array(maxima[:-1])
    print("max albedo", np.round(maxima, 4), "steps", np.round(steps, 4))
    assert steps.max() <= STEP_TOLERANCE, (maxima, steps)


@pytest.mark.slow
@pytest.mark.realdata
def test_replaced_table_keeps_the_energy_of_the_edit(chm_orange):
    """Our reader's albedo of the re-placed table is the edit's own, angle by angle: on the
    source's incident slices and between them (5, 50 and 85 degrees lie between chm_orange's
    0, 29.6, 42.6, 53.3, ..., 80.7 and 90)."""
    theta = np.radians([0.0, 5.0, 30.0, 50.0, 60.0, 80.0, 85.0])
    table = edit(chm_orange, FIT, {"roughness": 0.045})
    got = albedo(table, theta)
    want = intended_albedo(chm_orange, 0.045, theta)
    print("re-placed / intended", np.round(got / want, 4))
    np.testing.assert_allclose(got, want, rtol=0.02)


@pytest.mark.slow
@pytest.mark.realdata
@pytest.mark.parametrize("name", ["vch_silk_blue_rgb", "cm_military_green_rgb"])
def test_a_rougher_lobe_does_not_carry_the_measurements_asymmetry(rgl_dir, name):
    # roughness x2 brightens the pairs one of whose orders the gonioreflectometer did not
    # measure (11% of the verdict's pairs on vch_silk_blue): the re-placed table was 0.24 /
    # 0.10 non-reciprocal (the sources 0.02 / 0.03) and the verdict refused it
    from brdf_usd.fit import fit
    from brdf_usd.physics import reciprocity_error, verdict

    source = load(need(rgl_dir / f"{name}.bsdf"))
    f = fit(source, model="ggx", metric="log")
    table = edit(source, f, {"roughness": min(1.0, 2.0 * f.params["roughness"])})
    report = verdict(table, source)
    print(name, "reciprocity", report.reciprocity_error, "source", reciprocity_error(source))
    assert report.ok, report.messages
    assert report.reciprocity_error < 1.6 * reciprocity_error(source)
