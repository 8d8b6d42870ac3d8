"""The re-placement of an RGL lobe edit on real data: continuous in the edit, and the energy
of the edit itself (the transfer evaluated pointwise on the measurement).

The fit is chm_orange's GGX log fit as ``usdbrdf fit`` made it (written out here, so that a
better fit elsewhere does not move the sequence the issue measured); the edits are absolute
roughness values, as the issue gives them.
"""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.edit import EditSession, edit
from brdf_usd.edit.transfer import transfer
from brdf_usd.measured import load
from brdf_usd.models import resolve
from brdf_usd.physics import THETA_I, albedo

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
    """Directional albedo (n, 3) of the edit as a function: the transfer of the measurement
    (read by its own reconstruction) from the fit to the edited fit at every quadrature
    direction, with the auto transfer's tau and eps of the source (no grid of its own)."""
    model = resolve("ggx")
    fit = model.check(FIT["params"])
    edited = model.check({"roughness": roughness}, fit)
    session = EditSession(measured, model, fit, prepare=False, fit_error=FIT["errors"]["log"])
    tau, eps = session.tau_for(edited), session.eps_rho

    def rho(wi, wo):
        wi, wo = np.broadcast_arrays(wi, wo)
        return transfer("auto", measured.evaluate(wi, wo), model.evaluate(fit, wi, wo),
                        model.evaluate(edited, wi, wo), eps, tau)

    return albedo(rho, theta_i)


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
@pytest.mark.xfail(strict=True, reason=(
    "issue 16, open: with RGL edits no longer renormalised, the re-placed chm_orange table "
    "(roughness 0.086 -> 0.045) departs from the pointwise edit by up to 2x (0.48 against "
    "0.92 at 30 degrees); the re-placement's energy under the merged transfer is open"))
def test_replaced_table_keeps_the_energy_of_the_edit(chm_orange):
    """Our reader's albedo of the re-placed table is the edit's own (pointwise) albedo."""
    theta = np.radians([0.0, 30.0, 60.0, 80.0, 85.0])
    table = edit(chm_orange, FIT, {"roughness": 0.045})
    got = albedo(table, theta)
    want = intended_albedo(chm_orange, 0.045, theta)
    print("re-placed / intended", np.round(got / want, 4))
    np.testing.assert_allclose(got, want, rtol=0.03)
    # the source's own grid misses the grazing energy of the sharper lobe
    kept = albedo(edit(chm_orange, FIT, {"roughness": 0.045}, placement="keep"), theta)
    assert abs(kept[-1, 0] / want[-1, 0] - 1.0) > abs(got[-1, 0] / want[-1, 0] - 1.0)
