"""Every pixel of a GLSL render equals the numpy evaluation of the same BRDF, geometry and
lights (brdf_usd/render/reference.py), within 1e-3 relative, at 32x32.

The GPU computes in float32, numpy in float64. With the trilinear lookup (the measured
format's default) the interpolation maths is the same, so no pixel needs excluding, not even
at the silhouette. With the nearest lookup a handful of pixels land on the other side of a
bin boundary (float32 angles), which changes them by the table's bin-to-bin step; that test
bounds how many.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from brdf_usd.render import reference
from brdf_usd.render.previews import Renderer, Shading
from brdf_usd.render.scene import Lights, Scene, environment_lights

SIZE = 32
RTOL = 1e-3
ATOL = 1e-6  # radiance floor where the reference is (near) zero

PARAMS = {
    "ggx": {"diffuse": (0.2, 0.1, 0.05), "specular": (0.9, 0.5, 0.2), "roughness": 0.35},
    "ashikhmin_shirley": {"diffuse": (0.3, 0.2, 0.1), "specular": (0.05, 0.05, 0.05),
                          "exponent": 80.0},
    "abc": {"diffuse": (0.009164, 0.005649, 0.000424), "A": (1.68563, 1.147257, 0.418757),
            "B": 53.738525, "C": 1.51173, "ior": 9.031934},
    "lambert": {"diffuse": (0.6, 0.5, 0.4)},
}
FIT = {"diffuse": (0.3, 0.1, 0.05), "specular": (0.25, 0.3, 0.35), "roughness": 0.33}
EDIT = {"diffuse": (0.05, 0.2, 0.4), "specular": (0.6, 0.3, 0.1), "roughness": 0.18}


@pytest.fixture(scope="module")
def renderer(gl_context):
    r = Renderer(SIZE)
    yield r
    r.release()


def assert_pixels_equal(img, ref):
    assert img.shape == ref.shape
    np.testing.assert_array_equal(img[..., 3], ref[..., 3])  # same sphere coverage
    err = np.abs(img[..., :3] - ref[..., :3])
    bad = err > RTOL * np.abs(ref[..., :3]) + ATOL
    assert not bad.any(), (
        f"{int(bad.any(-1).sum())} pixels differ; worst {err.max():.3g} at "
        f"{np.unravel_index(err.argmax(), err.shape)}")


def test_glsl_models_match_reference_vectors(gl, renderer, vectors):
    """The shaders' formulas against values worked from the papers (not from this package)."""
    cases = json.loads((vectors / "models.json").read_text())["cases"]
    for case in cases:
        got = renderer.probe(Shading("analytic", case["model"], case["params"]),
                             np.array(case["wi"]), np.array(case["wo"]))
        want = np.array(case["rho"])
        np.testing.assert_allclose(got, want, rtol=RTOL, atol=1e-7, err_msg=case["model"])


@pytest.mark.parametrize("model", sorted(PARAMS))
def test_analytic_render_matches_numpy(gl, renderer, model):
    s = Shading("analytic", model, PARAMS[model])
    img = renderer.render(s)
    assert_pixels_equal(img, reference.render(s, SIZE))
    assert img[..., 3].sum() > 0.4 * SIZE * SIZE  # the sphere fills the frame


@pytest.mark.parametrize("hardware_filter", [True, False])
@pytest.mark.parametrize("table", ["analytic_table", "synthetic_table"])
def test_measured_render_matches_numpy(gl, request, table, hardware_filter):
    measured = request.getfixturevalue(table)
    if isinstance(measured, tuple):
        measured = measured[0]
    with Renderer(SIZE, hardware_filter=hardware_filter) as r:
        for shading in (Shading("measured", measured=measured),
                        Shading("edited", "ggx", FIT, EDIT, 0.0, measured),
                        Shading("edited", "ggx", FIT, EDIT, 0.4, measured)):
            assert_pixels_equal(r.render(shading), reference.render(shading, SIZE))


def test_measured_nearest_lookup(gl, renderer, synthetic_table):
    measured = synthetic_table[0]
    for shade in ("measured", "edited"):
        s = Shading(shade, "ggx", FIT, EDIT, 0.2, measured, "nearest")
        img, ref = renderer.render(s), reference.render(s, SIZE)
        err = np.abs(img[..., :3] - ref[..., :3])
        bad = (err > RTOL * np.abs(ref[..., :3]) + ATOL).any(-1)
        assert bad.sum() <= 0.01 * SIZE * SIZE, f"{bad.sum()} pixels differ ({shade})"


def test_edit_in_the_shader_is_the_table_edit(gl, renderer, analytic_table):
    """At bin centres the shader's edit equals brdf_usd.edit's edited table, bin for bin."""
    from brdf_usd.edit import EditSession
    from brdf_usd.measured.merl import bin_directions

    wi, wo = bin_directions()
    rng = np.random.default_rng(1)
    pick = rng.choice(np.flatnonzero(analytic_table.valid[:, 0]), 4000, replace=False)
    for transfer in ("additive", "ratio", "auto"):
        editor = EditSession(analytic_table, "ggx", FIT, transfer=transfer)
        for blend in (0.0, 0.5):
            want = editor.apply(EDIT, blend).samples[pick]
            s = Shading.for_editor(editor, EDIT, blend, "nearest")
            assert s.transfer == transfer and s.tau == editor.tau_for(EDIT)
            got = renderer.probe(s, wi[pick], wo[pick])
            np.testing.assert_allclose(got, want, rtol=RTOL, atol=1e-6)


def test_parameter_change_is_a_uniform_update(gl, renderer, analytic_table):
    base = Shading("edited", "ggx", FIT, FIT, 0.0, analytic_table)
    renderer.render(base)
    texture = renderer._table
    for rough in (0.12, 0.5):
        s = Shading("edited", "ggx", FIT, {**EDIT, "roughness": rough}, 0.1, analytic_table)
        assert_pixels_equal(renderer.render(s), reference.render(s, SIZE))
        assert renderer._table is texture and texture.glo > 0  # no new table
    # An edit equal to the fit shows the measurement itself.
    assert_pixels_equal(renderer.render(base),
                        reference.render(Shading("measured", measured=analytic_table), SIZE))


def test_many_lights_accumulate_over_passes(gl, renderer):
    rng = np.random.default_rng(3)
    d = rng.normal(size=(40, 3))
    lights = Lights(d, rng.uniform(0.0, 0.3, size=(40, 3)))  # 3 passes of <= 16
    s = Shading("analytic", "ggx", PARAMS["ggx"])
    assert_pixels_equal(renderer.render(s, lights),
                        reference.render(s, SIZE, lights=lights))


def test_key_light_comes_from_the_upper_left(gl, renderer):
    """Image orientation: row 0 is the top, the default key light is up and to the left."""
    img = renderer.render(Shading("analytic", "lambert", {"diffuse": (0.5, 0.5, 0.5)}))
    lum = img[..., :3].sum(-1) * img[..., 3]
    h = SIZE // 2
    assert lum[:h, :h].sum() > 1.5 * lum[h:, h:].sum()
    assert img[0, 0, 3] == 0 and np.allclose(img[0, 0, :3], Scene().background)


def test_uniform_environment_lights_lambert(gl):
    """A white furnace: constant radiance L over the sphere of directions lights a Lambertian
    surface of albedo a to radiance a L (the integral of a/pi L cos over the hemisphere)."""
    env = np.ones((32, 64, 3)) * np.array([1.0, 0.5, 0.25])
    lights = environment_lights(env, 1024)
    s = Shading("analytic", "lambert", {"diffuse": (0.5, 0.5, 0.5)})
    with Renderer(SIZE, scene=Scene(lights=lights)) as r:
        img = r.render(s, progress=False)
    sphere = img[img[..., 3] > 0, :3]
    np.testing.assert_allclose(sphere.mean(0), 0.5 * np.array([1.0, 0.5, 0.25]), rtol=0.01)
    np.testing.assert_allclose(sphere, np.broadcast_to(0.5 * np.array([1.0, 0.5, 0.25]),
                                                       sphere.shape), rtol=0.06)
    assert_pixels_equal(img, reference.render(s, SIZE, scene=Scene(lights=lights)))


def test_environment_importance_sampling_follows_the_light():
    """A map dark but for one bright patch: the lights gather there, and their sum is the
    patch's irradiance (radiance x solid angle)."""
    h, w = 64, 128
    env = np.zeros((h, w, 3))
    env[20:24, 40:44] = 100.0
    lights = environment_lights(env, 256)
    from brdf_usd.render.latlong import latlong_directions

    v = (np.arange(h) + 0.5) / h
    solid = (2 * np.pi / w) * (np.pi / h) * np.sin(np.pi * v)
    patch = 100.0 * solid[20:24].sum() * 4
    total = lights.radiance[:, 0].sum()
    assert total == pytest.approx(patch, rel=0.02)
    centre = latlong_directions(np.array(42 / w), np.array(22 / h))
    near = lights.directions @ centre > np.cos(np.radians(8))
    assert lights.radiance[near, 0].sum() > 0.97 * total
    again = environment_lights(env, 256)
    np.testing.assert_array_equal(again.directions, lights.directions)  # deterministic


def test_measured_table_matches_its_texels(gl, analytic_table):
    """The texture holds rho and the red-channel mask exactly as MerlBrdf defines them."""
    from brdf_usd.measured.merl import SHAPE, flat_index
    from brdf_usd.render.previews import table_texels

    tex = table_texels(analytic_table)
    assert tex.shape == (*SHAPE, 4) and tex.dtype == np.float32
    ih, jd, kp = 31, 41, 65  # in the block of holes
    assert tex[ih, jd, kp, 3] == 0 and np.all(tex[ih, jd, kp, :3] == 0)
    ih, jd, kp = 10, 20, 30
    k = flat_index(ih, jd, kp)
    np.testing.assert_allclose(tex[ih, jd, kp, :3], analytic_table.samples[k], rtol=1e-6)
    assert tex[ih, jd, kp, 3] == 1
    # every texel: rho rounded once to float32 where the channel and red are measured, else 0
    from brdf_usd.measured.merl import SCALE

    raw = analytic_table.raw.T
    red = raw[:, :1] >= 0
    want = np.where((raw >= 0) & red, raw * SCALE, 0.0).astype(np.float32)
    flat = tex.reshape(-1, 4)
    assert np.array_equal(flat[:, :3], want) and np.array_equal(flat[:, 3], red[:, 0])


def test_non_square_image(gl, analytic_table):
    s = Shading("edited", "ggx", FIT, EDIT, 0.0, analytic_table)
    with Renderer(40, 24) as r:
        img = r.render(s)
    assert img.shape == (24, 40, 4)
    assert_pixels_equal(img, reference.render(s, 40, 24))
    cover = img[..., 3] > 0
    cols = np.flatnonzero(cover.any(0))
    assert abs((cols[0] + cols[-1]) / 2 - 19.5) <= 0.5  # centred, not stretched
    assert cols[-1] - cols[0] + 1 == pytest.approx(np.flatnonzero(cover.any(1)).size, abs=1)


@pytest.mark.realdata
@pytest.mark.parametrize("name", ["chm_orange_rgb", "ilm_solo_m_68_rgb"])
def test_rgl_warp_in_glsl_matches_numpy(gl, rgl_dir, name):
    """RGL files render through their own warp in GLSL (no resampling), pixel for pixel as
    RglBrdf.evaluate_measured: measured, edited (left as measured outside the measured domain)
    and nearest."""
    from brdf_usd.measured import load

    from ..conftest import need

    measured = load(need(rgl_dir / f"{name}.bsdf"))
    with Renderer(SIZE) as r:
        for shading in (Shading("measured", measured=measured),
                        Shading("edited", "ggx", FIT, EDIT, 0.2, measured),
                        Shading("measured", measured=measured, interpolation="nearest")):
            assert shading.rgl
            assert_pixels_equal(r.render(shading), reference.render(shading, SIZE))
        assert sum(t.size[0] * t.size[1] for t in r._rgl.values()) * 12 < 4e6  # small tables
