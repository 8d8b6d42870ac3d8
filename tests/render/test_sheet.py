"""Contact sheets and BRDF slices."""

from __future__ import annotations

import numpy as np

from brdf_usd.colour import luminance
from brdf_usd.measured.coordinates import half_diff_from_directions
from brdf_usd.render.images import from_display
from brdf_usd.render.previews import Renderer, Shading
from brdf_usd.render.sheet import (
    COLUMNS,
    SheetRow,
    brdf_slice,
    contact_sheet,
    false_colour,
    slice_directions,
    slice_sheet,
)

FIT = {"diffuse": (0.3, 0.1, 0.05), "specular": (0.25, 0.3, 0.35), "roughness": 0.33}
EDIT = {"diffuse": (0.05, 0.2, 0.4), "specular": (0.6, 0.3, 0.1), "roughness": 0.18}


def test_slice_directions_are_theta_h_by_theta_d_at_phi_d_90():
    wi, wo = slice_directions(16)
    th, _, td, pd = half_diff_from_directions(wi, wo)
    centres = (np.arange(16) + 0.5) / 16 * np.pi / 2
    np.testing.assert_allclose(th, np.broadcast_to(centres[None, :], (16, 16)), atol=1e-9)
    np.testing.assert_allclose(td, np.broadcast_to(centres[:, None], (16, 16)), atol=1e-9)
    np.testing.assert_allclose(pd, np.pi / 2, atol=1e-9)


def test_brdf_slice_is_the_brdf_there():
    s = Shading("analytic", "ggx", EDIT)
    wi, wo = slice_directions(8)
    from brdf_usd.models import MODELS

    np.testing.assert_allclose(brdf_slice(s, 8), MODELS["ggx"].evaluate(EDIT, wi, wo))


def test_false_colour_is_monotone_and_saturates():
    v = np.linspace(0, 2, 50)
    lum = luminance(false_colour(v, 1.0))
    assert np.all(np.diff(lum[v <= 1]) > 0)
    np.testing.assert_allclose(false_colour(np.array([5.0]), 1.0), false_colour(np.ones(1), 1.0))
    # the display path's decoding is IEC 61966-2-1's: ((v + 0.055) / 1.055) ** 2.4 at 0.5
    np.testing.assert_allclose(from_display(np.array([0.0, 0.5, 1.0])),
                               [0.0, 0.21404114, 1.0], atol=5e-5)  # OCIO in float32


def test_contact_sheet_rows_and_columns(gl, analytic_table):
    rows = [SheetRow("a", analytic_table, "ggx", FIT, EDIT),
            SheetRow("b", analytic_table, "ggx", FIT, None)]
    size = 48
    with Renderer(size) as r:
        sheet, meta = contact_sheet(rows, size, renderer=r, residual="fit")
        _, edit_meta = contact_sheet(rows, size, renderer=r)  # the default
        measured = r.render(Shading("measured", measured=analytic_table))
        fit = r.render(Shading("analytic", "ggx", FIT))
        edited = r.render(Shading("analytic", "ggx", EDIT))
    assert meta["columns"] == [*COLUMNS[:-1], "|fit residual|"]
    assert edit_meta["columns"] == [*COLUMNS[:-1], "|edit residual|"]
    assert meta["materials"] == ["a", "b"] and meta["transfers"] == ["auto", "auto"]
    # the edit's residual, as the paper's Figure 1: |rho(p_edit) - rho(p_fit)|; the row without
    # an edit has none
    res = np.abs(luminance(edited) - luminance(fit))
    assert edit_meta["residual_max"] == np.percentile(res[res > 0], 99.5)
    assert sheet.shape[0] > 2 * size and sheet.shape[1] > 5 * size
    # Find the first row's measured tile in the sheet: it is the render as is (exposure 0).
    found = [(y, x) for y in range(sheet.shape[0] - size) for x in range(0, 20)
             if np.allclose(sheet[y, x : x + size], measured[0, :, :3])
             and np.allclose(sheet[y + size - 1, x : x + size], measured[-1, :, :3])]
    assert found, "measured tile not in the sheet"
    res = np.abs(luminance(measured) - luminance(fit))
    both = np.concatenate([res[res > 0]] * 2)  # the two rows have the same measured and fit
    assert meta["residual_max"] == np.percentile(both, 99.5)


def test_slice_sheet(analytic_table):
    rows = [SheetRow("a", analytic_table, "ggx", FIT, EDIT)]
    sheet, meta = slice_sheet(rows, 32)
    assert sheet.shape[1] > 5 * 32 and np.isfinite(sheet).all()
    assert meta["rho_max"] > 0
