"""Mitsuba 3 integrates the energy of re-placed (edited RGL) files: the directional albedo of
the written file, estimated by Mitsuba's own importance sampling of its ``measured`` BSDF,
is the intended edit's (the edit of the source table, integrated by our quadrature)."""

from __future__ import annotations

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba", reason="Mitsuba 3 is not installed (pip install "
                                           "brdf_usd[mitsuba])")

from brdf_usd.edit import edit  # noqa: E402
from brdf_usd.edit.replace import replace_edited  # noqa: E402
from brdf_usd.measured.synthetic import synthetic_merl  # noqa: E402
from brdf_usd.physics import albedo  # noqa: E402
from brdf_usd.render import mitsuba as mr  # noqa: E402

from .test_mitsuba import EDIT, FIT, GOLD  # noqa: E402

#: Incident angles of the comparison (degrees).
THETA_DEG = (0.0, 30.0, 60.0, 80.0)
#: The goal: Mitsuba's albedo of a re-placed file within 2% of the intended table's.
TOLERANCE = 0.02


def mitsuba_albedo(path, theta_deg, n: int = 192) -> np.ndarray:
    """Directional albedo (len(theta_deg), 3) of a tensor file by Mitsuba's ``sample``: the
    mean of its sample weights (BRDF cos / pdf) over an n x n stratified grid."""
    mr.import_mitsuba()
    bsdf = mr.load_measured(path)
    ctx = mi.BSDFContext()
    si = mi.SurfaceInteraction3f()
    si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
    out = np.zeros((len(theta_deg), 3))
    u = (np.arange(n) + 0.5) / n
    for k, t in enumerate(np.radians(theta_deg)):
        si.wi = mi.Vector3f(float(np.sin(t)), 0.0, float(np.cos(t)))
        acc = np.zeros(3)
        for a in u:
            for b in u:
                _, w = bsdf.sample(ctx, si, 0.5, mi.Point2f(float(a), float(b)))
                acc += (w[0], w[1], w[2])
        out[k] = acc / (n * n)
    return out


@pytest.mark.slow
def test_mitsuba_albedo_of_a_replaced_file_is_the_edits(tmp_path):
    gold = synthetic_merl(**GOLD)[0]
    path = replace_edited(gold, FIT, EDIT, transfer="ratio").save(tmp_path / "edited.bsdf")
    want = albedo(edit(gold, FIT, EDIT, transfer="ratio"), np.radians(THETA_DEG))
    got = mitsuba_albedo(path, THETA_DEG)
    print("Mitsuba / intended", np.round(got / want, 4))
    np.testing.assert_allclose(got, want, rtol=TOLERANCE)


@pytest.mark.slow
@pytest.mark.realdata
def test_mitsuba_albedo_of_a_replaced_real_rgl_edit(rgl_dir, tmp_path):
    from brdf_usd.measured import load

    from ..conftest import need
    from ..measured.test_rgl_replace import FIT as ORANGE
    from ..measured.test_rgl_replace import intended_albedo

    source = load(need(rgl_dir / "chm_orange_rgb.bsdf"))
    table = edit(source, ORANGE, {"roughness": 0.045})
    path = table.save(tmp_path / "chm_orange_edited.bsdf")
    theta = (*THETA_DEG, 85.0)
    got = mitsuba_albedo(path, theta)
    ours = albedo(table, np.radians(theta))
    want = intended_albedo(source, 0.045, np.radians(theta))
    print("Mitsuba / ours", np.round(got / ours, 4))
    print("Mitsuba / intended", np.round(got / want, 4))
    # what our reader reads (at 85 degrees Mitsuba's 192 x 192 sample estimate is within 1.5%)
    np.testing.assert_allclose(got[:-1], ours[:-1], rtol=0.005, atol=1e-3)
    np.testing.assert_allclose(got[-1], ours[-1], rtol=0.015)
    np.testing.assert_allclose(got[:-1], want[:-1], rtol=TOLERANCE, atol=1e-3)
    np.testing.assert_allclose(got[-1], want[-1], rtol=0.03)  # grazing: the format's limit
