"""Fixtures of the render tests: the real EGL context (skip with the reason when none) and
small measured tables built here."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def gl_context():
    """The process's EGL context; the rendering tests skip, saying why, where EGL is unusable."""
    from brdf_usd.render.context import egl_status, get_context

    ok, why = egl_status()
    if not ok:
        pytest.skip(f"no usable EGL context: {why}")
    return get_context()


@pytest.fixture
def gl(gl_context):
    """The context, with its GL error state checked clean before and after the test."""
    assert gl_context.error == "GL_NO_ERROR"
    yield gl_context
    assert gl_context.error == "GL_NO_ERROR"


#: The GGX parameters of the analytic table below.
TABLE_PARAMS = {"diffuse": (0.35, 0.12, 0.05), "specular": (0.3, 0.35, 0.4), "roughness": 0.3}


@pytest.fixture(scope="session")
def analytic_table():
    """A MERL table of GGX at the bin centres, with a ripple (detail no fit has) and
    unmeasured bins: below the horizon and a block of holes."""
    from brdf_usd.measured.merl import SHAPE, MerlBrdf, bin_centres, bin_directions
    from brdf_usd.models import MODELS

    wi, wo = bin_directions()
    rho = MODELS["ggx"].evaluate(TABLE_PARAMS, wi, wo)
    _, td, pd = bin_centres()
    rho = rho * (1.0 + 0.2 * np.sin(3.0 * pd) * np.cos(td))[:, None]
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    holes = np.zeros(SHAPE, bool)
    holes[30:34, 40:44, 60:70] = True
    valid &= ~holes.ravel()
    return MerlBrdf.from_values(rho, valid)


@pytest.fixture(scope="session")
def synthetic_table():
    """The measured-like synthetic red plastic (coat, retro-reflection, noise, holes)."""
    from brdf_usd.measured.synthetic import SYNTHETIC_MATERIALS, synthetic_merl

    return synthetic_merl(seed=0, **SYNTHETIC_MATERIALS["red_plastic"])
