"""Small golden PNGs (64x64) guard the look of previews against regressions: under the
three-light rig (``Scene()``) and, ``studio_*``, the default of ``usdbrdf preview`` and of
published previews (the built-in studio environment, MIS-sampled).

Regenerate after an intended change with ``BRDF_USD_UPDATE_GOLDEN=1 pytest
tests/render/test_golden.py`` and look at the images before committing them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from brdf_usd.render import images
from brdf_usd.render.previews import Renderer, Shading, default_scene

GOLDEN = Path(__file__).parent / "golden"
SIZE = 64
FIT = {"diffuse": (0.3, 0.1, 0.05), "specular": (0.25, 0.3, 0.35), "roughness": 0.33}
EDIT = {"diffuse": (0.05, 0.2, 0.4), "specular": (0.6, 0.3, 0.1), "roughness": 0.18}
CHROME = {"diffuse": (0.0, 0.0, 0.0), "specular": (0.95, 0.95, 0.95), "roughness": 0.03}


def _shadings(table):
    return {
        "analytic_ggx": Shading("analytic", "ggx", EDIT),
        "measured": Shading("measured", measured=table),
        "edited": Shading("edited", "ggx", FIT, EDIT, 0.3, table, transfer="additive"),
        "edited_auto": Shading("edited", "ggx", FIT, EDIT, 0.0, table, transfer="auto"),
        "studio_chrome": Shading("analytic", "ggx", CHROME),
        "studio_measured": Shading("measured", measured=table),
        "studio_edited": Shading("edited", "ggx", FIT, EDIT, 0.3, table, transfer="additive"),
    }


@pytest.mark.parametrize("name", ["analytic_ggx", "measured", "edited", "edited_auto",
                                  "studio_chrome", "studio_measured", "studio_edited"])
def test_golden(gl, analytic_table, name, tmp_path):
    with Renderer(SIZE, scene=default_scene() if name.startswith("studio") else None) as r:
        image = r.render(_shadings(analytic_table)[name])
    golden = GOLDEN / f"{name}.png"
    out, _ = images.write_image_pair(tmp_path / f"{name}.png", image)
    if os.environ.get("BRDF_USD_UPDATE_GOLDEN") == "1":
        golden.write_bytes(out.read_bytes())
    if not golden.is_file():
        pytest.fail(f"{golden} missing; run with BRDF_USD_UPDATE_GOLDEN=1 to create it")
    got, _ = images.read_image(out)
    want, _ = images.read_image(golden)
    diff = np.abs(got - want) * 255
    assert diff.max() <= 3.0, f"{name}: up to {diff.max():.0f}/255 off the golden image"
    assert (diff > 1.0).mean() <= 0.005, f"{name}: {(diff > 1).mean():.2%} pixels off by > 1"
    assert golden.stat().st_size < 20_000
