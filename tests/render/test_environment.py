"""Environment lighting by multiple importance sampling, and the built-in studio map.

The MIS renders are checked against independent references: the exact answer for a Lambertian
sphere under a uniform sky, the converged light-sampling estimate of the same integral (the
existing ``environment_lights``) for every model's lobe sampling and the measured table's, and
their noise against a 4096-sample render, next to the old light sampling's (thresholds measured
on llvmpipe: see each test).
"""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.errors import ParameterValueError
from brdf_usd.render import environment as envmod
from brdf_usd.render.environment import Environment, distribution, studio, studio_environment
from brdf_usd.render.latlong import latlong_directions
from brdf_usd.render.previews import Renderer, Shading
from brdf_usd.render.scene import Scene, environment_lights

SIZE = 64
CHROME = Shading("analytic", "ggx", {"diffuse": (0.0,) * 3, "specular": (0.95,) * 3,
                                     "roughness": 0.03})
GOLD = Shading("analytic", "ggx", {"diffuse": (0.0,) * 3, "specular": (1.0, 0.71, 0.29),
                                   "roughness": 0.4})


def _render(shading, scene, size=SIZE):
    with Renderer(size, scene=scene) as r:
        return r.render(shading)


def _rel_error(img, ref):
    """(RMSE, max |error|) over the sphere's pixels, relative to the reference's mean."""
    m = ref[..., 3] > 0
    e = img[m, :3] - ref[m, :3]
    mean = ref[m, :3].mean()
    return float(np.sqrt((e**2).mean()) / mean), float(np.abs(e).max() / mean)


def test_studio_is_deterministic_and_lit_where_it_says():
    a, b = studio_environment(128), studio_environment(128)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (64, 128, 3) and a.dtype == np.float32 and np.all(a > 0)
    h, w = a.shape[:2]
    u, v = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    d = latlong_directions(u, v)
    key = d @ (np.array([-1.0, 0.9, 1.1]) / np.linalg.norm([-1.0, 0.9, 1.1]))
    lum = a @ np.array([0.2126, 0.7152, 0.0722])
    assert lum[key > 0.999].min() > 5.0  # the key softbox, upper left in front
    assert lum[d[..., 1] < -0.5].max() < 0.1  # the dark floor
    assert repr(studio(64)) == repr(studio(64)) and "samples=64" in repr(studio(64))
    with pytest.raises(ParameterValueError, match="width"):
        studio_environment(4)


def test_distribution_is_a_distribution():
    img = np.random.default_rng(1).uniform(0, 3, (16, 32, 3))
    d = distribution(img)
    assert np.isclose(d.p.sum(), 1.0) and np.isclose(d.density.mean(), 1.0)
    assert d.row_cdf[0] == 0 and d.row_cdf[-1] == 1 and np.all(np.diff(d.row_cdf) > 0)
    assert np.all(d.col_cdf[:, 0] == 0) and np.all(d.col_cdf[:, -1] == 1)
    assert np.all(np.diff(d.col_cdf, axis=1) > 0)


def test_guide_tables_bound_the_inversion():
    """For every u, the bin of the CDF's inversion lies between the guide entries of its cell
    (what the shaders' short search relies on)."""
    img = np.zeros((16, 32, 3))
    img[3:5, 7:9] = 1e4  # a sharp light: many cells point at the same few bins
    d = distribution(img)
    for table, cdf in ((d.row_table[0], d.row_cdf), (d.col_table[4], d.col_cdf[4])):
        n = cdf.size - 1
        np.testing.assert_array_equal(table[:, 0], cdf.astype(np.float32))
        u = np.random.default_rng(3).random(20000)
        k = np.clip(np.searchsorted(table[:, 0], u.astype(np.float32), side="right") - 1,
                    0, n - 1)
        j = np.minimum((u * n).astype(int), n - 1)
        guide = table[:, 1].astype(int)
        assert np.all(guide[j] <= k) and np.all(k <= guide[j + 1])


def test_environment_shrinks_wide_maps_by_a_box_filter():
    img = np.random.default_rng(2).uniform(0, 1, (8, 2 * envmod.MAX_WIDTH, 3))
    env = Environment(img)
    assert env.image.shape == (4, envmod.MAX_WIDTH, 3)
    np.testing.assert_allclose(env.image[0, 0], img[:2, :2].mean(axis=(0, 1)), rtol=1e-6)
    assert Environment(np.ones((2, 3 * envmod.MAX_WIDTH, 3))).image.shape == (1, 2048, 3)
    bad = np.full((4, 8, 3), np.nan)
    bad[0, 0] = (np.inf, -1.0, 2.0)
    np.testing.assert_array_equal(Environment(bad).image[0, 0], (0.0, 0.0, 2.0))
    with pytest.raises(ParameterValueError, match="samples"):
        Environment(img, samples=0)
    with pytest.raises(ParameterValueError, match=r"\(H, W, 3\)"):
        Environment(np.ones((4, 8)))


def test_lambert_under_a_uniform_sky_is_its_albedo(gl):
    """The integral over the hemisphere of (albedo / pi) L cos is albedo L at every pixel
    (llvmpipe, 256 samples: mean off by 5e-5, the worst pixel by 0.6%)."""
    sky = np.array([1.0, 0.5, 0.25])
    env = Environment(np.ones((32, 64, 3)) * sky, samples=256)
    albedo = np.array([0.6, 0.5, 0.4])
    img = _render(Shading("analytic", "lambert", {"diffuse": tuple(albedo)}), Scene(
        environment=env), 32)
    m = img[..., 3] > 0
    q = img[m, :3] / (albedo * sky)
    np.testing.assert_allclose(q.mean(axis=0), 1.0, atol=5e-4)
    np.testing.assert_allclose(q, 1.0, atol=0.015)
    assert np.all(img[~m, 3] == 0)


@pytest.mark.parametrize("name", ["ggx", "ashikhmin_shirley", "abc", "measured", "edited"])
def test_mis_converges_to_the_light_sampling_estimate(gl, analytic_table, name):
    """Both estimate the same integral; a lobe pdf that is not its sampling's would show."""
    fit = {"diffuse": (0.3, 0.1, 0.05), "specular": (0.25, 0.3, 0.35), "roughness": 0.33}
    shading = {
        "ggx": GOLD,
        "ashikhmin_shirley": Shading("analytic", "ashikhmin_shirley", {
            "diffuse": (0.3,) * 3, "specular": (0.3,) * 3, "exponent": 30.0}),
        "abc": Shading("analytic", "abc", {"diffuse": (0.01,) * 3, "A": (1.7, 1.1, 0.4),
                                           "B": 53.7, "C": 1.5, "ior": 9.0}),
        "measured": Shading("measured", measured=analytic_table),
        "edited": Shading("edited", "ggx", fit, {**fit, "roughness": 0.2}, 0.2, analytic_table),
    }[name]
    env = studio(1024)
    mis = _render(shading, Scene(environment=env), 24)
    lights = _render(shading, Scene(lights=environment_lights(env.image, 16384)), 24)
    m = lights[..., 3] > 0
    ratio = mis[m, :3].mean(axis=0) / lights[m, :3].mean(axis=0)
    # measured on llvmpipe: within 0.05% (ggx, abc, as) and 0.1% (measured); 0.5% allowed
    np.testing.assert_allclose(ratio, 1.0, atol=5e-3)


def test_chrome_and_rough_gold_converge_without_fireflies(gl):
    """Relative RMSE against 4096 samples, 64 px (llvmpipe, measured):
    chrome 1.0% (MIS, 256 samples) vs 1160% (1024 lights), max pixel error 14% vs 47000%;
    gold 2.0% vs 5.3%, max 22% vs 43%."""
    ref_env = studio(4096)
    for shading, mis_max, old_min in ((CHROME, (0.02, 0.3), (5.0, 100.0)),
                                      (GOLD, (0.03, 0.35), (0.04, 0.3))):
        ref = _render(shading, Scene(environment=ref_env))
        new = _rel_error(_render(shading, Scene(environment=studio())), ref)
        old = _rel_error(_render(shading, Scene(lights=environment_lights(ref_env.image, 1024))),
                         ref)
        assert new[0] < mis_max[0] and new[1] < mis_max[1], new
        assert old[0] > old_min[0] and old[1] > old_min[1], old


def test_environment_renders_are_deterministic_and_lights_still_win(gl):
    scene = Scene(environment=studio(32))
    a = _render(GOLD, scene, 24)
    b = _render(GOLD, scene, 24)
    np.testing.assert_array_equal(a, b)
    with Renderer(24, scene=scene) as r:
        rig = r.render(GOLD, lights=Scene().lights)
    np.testing.assert_array_equal(rig, _render(GOLD, Scene(), 24))


def test_the_reference_samples_the_scene_s_environment(gl):
    from brdf_usd.render import reference

    scene = Scene(environment=studio(1024))
    ref = reference.render(GOLD, 16, scene=scene)
    img = _render(GOLD, scene, 16)
    m = img[..., 3] > 0
    np.testing.assert_array_equal(ref[..., 3] > 0, m)
    np.testing.assert_allclose(img[m, :3].mean(axis=0), ref[m, :3].mean(axis=0), rtol=0.01)


def _ggx_table(*lobes):
    from brdf_usd.measured.merl import MerlBrdf, bin_directions
    from brdf_usd.models import MODELS

    wi, wo = bin_directions()
    rho = sum(MODELS["ggx"].evaluate(p, wi, wo) for p in lobes)
    return MerlBrdf.from_values(rho, (wi[:, 2] > 0) & (wo[:, 2] > 0))


@pytest.mark.parametrize("rough", [0.1, 0.3])
def test_table_lobes_recover_a_known_ggx(rough):
    """A measured table without a fit is sampled by the GGX lobe its peak shows."""
    from brdf_usd.render.lobes import table_lobes

    truth = {"diffuse": (0.2,) * 3, "specular": (0.3,) * 3, "roughness": rough}
    (lobe,) = table_lobes(Shading("measured", measured=_ggx_table(truth)))
    assert lobe["roughness"] == pytest.approx(rough, rel=0.05)
    assert lobe["specular"][0] == pytest.approx(0.3, rel=0.25)  # sets only the mixture weight
    assert lobe["diffuse"][0] == pytest.approx(0.2, rel=0.1)


def test_table_lobes_see_a_coat_over_a_broad_lobe():
    from brdf_usd.render.lobes import sampling_lobe, table_lobes

    coat = {"diffuse": (0.0,) * 3, "specular": (0.04,) * 3, "roughness": 0.08}
    base = {"diffuse": (0.05,) * 3, "specular": (0.5,) * 3, "roughness": 0.5}
    shading = Shading("measured", measured=_ggx_table(coat, base))
    first, second = table_lobes(shading)
    assert first["roughness"] == pytest.approx(0.08, rel=0.25)
    assert second["roughness"] > 2 * first["roughness"]
    model, lobes = sampling_lobe(shading)
    assert model == "ggx" and len(lobes) == 2 and lobes[0][1] == lobes[1][1]


def test_an_rgl_file_under_the_studio_matches_its_merl_source(gl):
    """An RGL file's own tables (seven texture units) and the environment's (three more) are
    bound side by side: the RGL file written from a MERL table renders under the studio as
    the table does (they once shared units, and the RGL shading read the map's CDFs)."""
    from brdf_usd.measured.rgl.writer import resample
    from brdf_usd.measured.synthetic import synthetic_merl

    merl = synthetic_merl()[0]
    rgl = resample(merl)
    scene = Scene(environment=studio(256))
    a = _render(Shading("measured", measured=merl), scene)
    b = _render(Shading("measured", measured=rgl), scene)
    inside = (a[..., 3] > 0) & (b[..., 3] > 0)
    assert np.isfinite(b[..., :3]).all()
    rel = np.abs(b[..., :3] - a[..., :3])[inside].mean() / a[..., :3][inside].mean()
    assert rel < 0.03, rel
