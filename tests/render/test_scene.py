"""The scene shared by the GLSL renderer and the numpy reference (no OpenGL needed)."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.errors import FormatError, ParameterValueError
from brdf_usd.render import images
from brdf_usd.render.latlong import latlong_directions
from brdf_usd.render.scene import (
    Camera,
    Lights,
    geometry,
    onb,
    read_environment,
)


def test_onb_is_orthonormal_and_right_handed():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(500, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t, b = onb(n)
    for v in (t, b):
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(t * b, 1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(t * n, 1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, b), n, atol=1e-12)


def test_geometry_of_the_sphere():
    cam = Camera()
    g = geometry(cam, 64, 64)
    np.testing.assert_allclose(np.linalg.norm(g.n, axis=1), 1.0)
    assert np.all(g.wo[:, 2] > 0)  # the view direction is above every hit's horizon
    # The silhouette: a circle of radius tan(asin(1/D)) / tan(fov/2) in NDC.
    r = np.tan(np.arcsin(1 / cam.distance)) / np.tan(np.radians(cam.fov_deg) / 2)
    rows = np.flatnonzero(g.hit.any(1))
    assert (rows[-1] - rows[0] + 1) / 64 == pytest.approx(r, abs=2 / 64)
    # The centre pixel looks straight at the pole facing the camera.
    centre = geometry(cam, 1, 1)
    np.testing.assert_allclose(centre.n, [[0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(centre.wo, [[0, 0, 1]], atol=1e-12)


def test_bad_scene_values_are_named():
    with pytest.raises(ParameterValueError, match="distance"):
        Camera(distance=0.5)
    with pytest.raises(ParameterValueError, match="fov_deg"):
        Camera(fov_deg=180)
    with pytest.raises(ParameterValueError, match="2 directions but 1"):
        Lights([[0, 0, 1], [0, 1, 0]], [[1, 1, 1]])
    with pytest.raises(ParameterValueError, match="non-zero"):
        Lights([[0, 0, 0]], [[1, 1, 1]])


def test_latlong_orientation():
    np.testing.assert_allclose(latlong_directions(np.array(0.5), np.array(0.5)), [0, 0, -1],
                               atol=1e-12)
    np.testing.assert_allclose(latlong_directions(np.array(0.3), np.array(0.0)), [0, 1, 0],
                               atol=1e-12)
    np.testing.assert_allclose(latlong_directions(np.array(0.75), np.array(0.5)), [1, 0, 0],
                               atol=1e-12)


def test_read_environment(tmp_path):
    env = np.random.default_rng(0).uniform(0, 5, (8, 16, 3)).astype(np.float32)
    images.write_exr(tmp_path / "e.exr", env)
    np.testing.assert_array_equal(read_environment(tmp_path / "e.exr"), env)
    with pytest.raises(FormatError, match=r"valid extensions: '.exr' or '.hdr'"):
        read_environment(tmp_path / "e.png")
    with pytest.raises(FormatError, match="no such environment map"):
        read_environment(tmp_path / "none.hdr")
    (tmp_path / "bad.exr").write_bytes(b"not an image")
    with pytest.raises(FormatError, match=r"bad\.exr"):
        read_environment(tmp_path / "bad.exr")
