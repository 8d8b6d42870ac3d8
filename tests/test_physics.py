"""Directional albedo, reciprocity and the plausibility report, against closed forms."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from scipy.integrate import quad

from brdf_usd import MODELS
from brdf_usd.errors import ParameterValueError
from brdf_usd.measured.merl import N_BINS, SCALE, MerlBrdf
from brdf_usd.models import LAMBERT
from brdf_usd.physics import (
    ALBEDO_TOLERANCE,
    RECIPROCITY_TOLERANCE,
    THETA_I,
    Report,
    albedo,
    hemisphere_quadrature,
    measured_albedo,
    model_albedo,
    plausibility,
    reciprocity_error,
)

THETA = np.radians([0.0, 10.0, 30.0, 45.0, 60.0, 75.0, 85.0, 89.0])


def constant(value):
    return lambda wi, wo: np.broadcast_to(np.asarray(value, float), wo.shape)


def cosine_power(k):
    return lambda wi, wo: np.repeat((np.clip(wo[..., 2], 0, None) ** k)[..., None], 3, axis=-1)


def phong(n):
    """Energy-normalized Phong lobe around the mirror direction, per unit projected solid angle:
    rho cos_o = (n + 1) / (2 pi) max(0, r . wo)^n, whose albedo is 1 when the lobe is whole."""

    def rho(wi, wo):
        r = wi * np.array([-1.0, -1.0, 1.0])
        c = np.clip(np.sum(r * wo, axis=-1), 0.0, None)
        cos_o = wo[..., 2]
        v = (n + 1) / (2 * np.pi) * c**n / np.where(cos_o > 0, cos_o, 1.0)
        return np.repeat(v[..., None], 3, axis=-1)

    return rho


def phong_reference(n, theta):
    """The same albedo by 1D adaptive quadrature: the fraction of each ring around r that is
    above the horizon is arccos(-cot(a) cot(theta)) / pi."""
    if theta == 0.0:
        return 1.0

    def ring(a):
        if a == 0.0:
            return 0.0
        x = -1.0 / (math.tan(a) * math.tan(theta))
        frac = math.acos(max(-1.0, min(1.0, x))) / math.pi
        return (n + 1) * math.cos(a) ** n * math.sin(a) * frac

    top = min(math.pi / 2, 40.0 / math.sqrt(n + 1))
    kink = [math.pi / 2 - theta] if math.pi / 2 - theta < top else None
    return quad(ring, 0.0, top, points=kink, limit=500, epsabs=1e-13, epsrel=1e-12)[0]


def test_lambert_albedo_is_the_diffuse_colour_exactly():
    a = model_albedo(LAMBERT, {"diffuse": (0.9, 0.5, 0.1)}, THETA)
    np.testing.assert_allclose(a, np.broadcast_to([0.9, 0.5, 0.1], a.shape), rtol=1e-12)
    # A constant callable of 1/pi is the same white Lambertian surface.
    np.testing.assert_allclose(albedo(constant(1 / np.pi), THETA), 1.0, rtol=1e-12)


@pytest.mark.parametrize("k", [1, 2, 4, 8])
def test_cosine_power_albedo_matches_its_closed_form(k):
    # integral of cos^k(theta_o) cos(theta_o) over the hemisphere = 2 pi / (k + 2).
    a = albedo(cosine_power(k), THETA)
    np.testing.assert_allclose(a, 2 * np.pi / (k + 2), rtol=1e-3)


@pytest.mark.parametrize("n", [1.0, 10.0, 1e3, 1e5, 1e6])
def test_phong_lobes_from_broad_to_mirror_like(n):
    a = albedo(phong(n), THETA)[:, 0]
    ref = np.array([phong_reference(n, t) for t in THETA])
    np.testing.assert_allclose(a, ref, rtol=5e-3)
    if n >= 1e5:  # the lobe is whole, even 1 degree above the horizon for n = 1e6
        np.testing.assert_allclose(a[:-1], 1.0, rtol=2e-3)


def test_quadrature_nodes_are_above_the_horizon_and_weights_integrate_constants():
    wi, wo, w = hemisphere_quadrature(THETA)
    assert wi.shape == (len(THETA), 1, 3) and wo.shape[:2] == w.shape
    np.testing.assert_allclose(np.linalg.norm(wo, axis=-1), 1.0, rtol=1e-12)
    assert np.all(wo[..., 2] >= 0) and np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=1), np.pi, rtol=1e-13)
    with pytest.raises(ParameterValueError, match="theta_i"):
        hemisphere_quadrature(np.array([0.1, 2.0]))


def test_ggx_albedo_is_bounded_by_its_fresnel_reflectance():
    # specular 1, no diffuse: Fresnel 1, so the albedo is what masking-shadowing keeps (< 1).
    for roughness in (0.05, 0.2, 0.5):
        a = model_albedo("ggx", {"diffuse": 0, "specular": 1.0, "roughness": roughness}, THETA)
        assert np.all(a <= 1.0 + 1e-3) and np.all(a > 0.5)
    # Halving F0 at normal incidence roughly halves a smooth dielectric's albedo.
    a1, a2 = (
        model_albedo("ggx", {"diffuse": 0, "specular": f0, "roughness": 0.1}, [0.0])[0, 0]
        for f0 in (0.04, 0.02)
    )
    assert a1 <= 0.04 * 1.01 and abs(a2 / a1 - 0.5) < 0.02


def test_implausible_model_is_flagged():
    report = plausibility("ggx", {"diffuse": 1.0, "specular": 1.0, "roughness": 0.3})
    assert not report.ok
    assert min(report.max_albedo) > 1.5
    assert len(report.messages) == 3 and all("albedo" in m for m in report.messages)
    assert plausibility(MODELS["abc"]).ok


def test_plausible_model_passes_with_its_albedo_and_angle():
    p = {"diffuse": (0.6, 0.3, 0.1), "specular": 0.0, "exponent": 10.0}
    report = plausibility("ashikhmin_shirley", p)
    assert report.ok and report.messages == ()
    assert report.reciprocity_error < 1e-12
    a = model_albedo("ashikhmin_shirley", p, THETA_I)
    np.testing.assert_allclose(report.max_albedo, a.max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(report.max_albedo_theta_deg, np.degrees(THETA_I[a.argmax(axis=0)]))
    # The red channel is mostly the coupled diffuse term, brightest at normal incidence.
    assert report.max_albedo_theta_deg[0] == 0.0


def test_non_reciprocal_brdf_is_detected():
    def skewed(wi, wo):  # brighter when lit from near the normal than when seen from it
        v = (1.0 + 0.5 * (wi[..., 2] - wo[..., 2])) * 0.5 / np.pi
        return np.repeat(v[..., None], 3, axis=-1)

    err = reciprocity_error(skewed)
    assert err > RECIPROCITY_TOLERANCE
    report = plausibility(skewed)
    assert not report.ok and any("reciprocity" in m for m in report.messages)
    assert reciprocity_error(constant(0.1)) == 0.0
    assert reciprocity_error(constant(0.0)) == 0.0
    for name in MODELS:
        assert reciprocity_error(lambda wi, wo, m=MODELS[name]: m.evaluate({}, wi, wo)) < 1e-12


def test_nan_values_make_the_report_fail():
    def broken(wi, wo):
        out = np.full(wo.shape, 0.1)
        out[wo[..., 2] > 0.99] = np.nan
        return out

    report = plausibility(broken, reciprocity=False)
    assert not report.ok and "not finite" in report.messages[0]
    assert report.reciprocity_error is None
    json.dumps(report.to_dict(), allow_nan=False)


def test_report_to_dict_is_json():
    report = plausibility(constant(0.2), theta_i=np.radians([0.0, 45.0]))
    d = json.loads(json.dumps(report.to_dict(), allow_nan=False))
    assert d["ok"] is True and d["theta_i_deg"] == [0.0, 45.0]
    np.testing.assert_allclose(d["max_albedo"], 0.2 * np.pi, rtol=1e-12)
    assert d["albedo_tolerance"] == ALBEDO_TOLERANCE
    assert isinstance(report, Report)


def test_full_merl_table_plausibility_and_speed():
    # A constant raw value v gives rho = v * scale: here albedo = scale = (1, 1.15, 1.66).
    t0 = time.perf_counter()
    report = plausibility(MerlBrdf(np.full((3, N_BINS), 1500 / np.pi)))
    seconds = time.perf_counter() - t0
    np.testing.assert_allclose(report.max_albedo, SCALE * 1500, rtol=1e-9)
    assert report.reciprocity_error < 1e-12
    assert not report.ok and len(report.messages) == 2  # green and blue only
    assert "channel g" in report.messages[0] and "channel b" in report.messages[1]
    assert seconds < 3.0, f"plausibility of a full MERL table took {seconds:.2f} s"
    dim = MerlBrdf(np.full((3, N_BINS), 0.9 / np.pi) / SCALE[:, None])
    report = plausibility(dim)
    assert report.ok
    np.testing.assert_allclose(report.max_albedo, 0.9, rtol=1e-9)


def test_measured_albedo_of_a_tabulated_model_matches_the_model():
    model = MODELS["ashikhmin_shirley"]
    p = {"diffuse": (0.5, 0.3, 0.1), "specular": (0.1, 0.2, 0.4), "exponent": 200.0}
    wi, wo = MerlBrdf(np.zeros((3, N_BINS))).directions
    table = MerlBrdf.from_values(model.evaluate(p, wi, wo))
    theta = np.radians([0.0, 30.0, 60.0, 80.0])
    np.testing.assert_allclose(measured_albedo(table, theta), model_albedo(model, p, theta),
                               rtol=0.02)


@pytest.mark.realdata
def test_real_merl_gold_paint_albedo_agrees_with_its_published_abc_fit(merl_from_nbrdf):
    from brdf_usd import load

    measured = load(merl_from_nbrdf("gold-metallic-paint"))
    report = plausibility(measured)
    assert report.ok and report.reciprocity_error < 1e-12
    # Löw et al.'s ABC fit of the same material (an independent side): same energy.
    fit = {"diffuse": (0.009164, 0.005649, 0.000424), "A": (1.68563, 1.147257, 0.418757),
           "B": 53.738525, "C": 1.51173, "ior": 9.031934}
    theta = np.radians([0.0, 30.0, 60.0])
    np.testing.assert_allclose(measured_albedo(measured, theta), model_albedo("abc", fit, theta),
                               atol=0.02)


@pytest.mark.realdata
@pytest.mark.parametrize("name", ["chm_orange_rgb", "irid_flake_paint1_rgb", "vch_silk_blue_rgb"])
def test_real_rgl_measurements_are_reciprocal_within_tolerance(rgl_dir, name):
    from brdf_usd import load

    measured = load(rgl_dir / f"{name}.bsdf")
    err = reciprocity_error(measured)
    assert 0.0 <= err < RECIPROCITY_TOLERANCE
    a = measured_albedo(measured, np.radians([0.0, 40.0, 80.0]))
    assert np.all(a > 0.01) and np.all(a < 1.0)


def test_verdict_judges_the_table_and_its_reciprocity_against_the_source():
    from brdf_usd.physics import RECIPROCITY_GROWTH, reciprocity_error, verdict

    def skewed(k):
        """A BRDF whose reciprocity error grows with k (rho depends on theta_i only)."""
        def rho(wi, wo):
            v = 0.1 * (1.0 + k * np.asarray(wi)[..., 2:3]) / (1.0 + k)
            return np.broadcast_to(v, (*np.shape(wi)[:-1], 3))
        return rho

    src = skewed(0.35)
    e_src = reciprocity_error(src)
    assert RECIPROCITY_TOLERANCE < e_src < RECIPROCITY_TOLERANCE * RECIPROCITY_GROWTH * 1.5
    # judged on its own, the measurement's own error fails; as an edit of that measurement,
    # keeping its error passes, and raising it well beyond fails
    assert not verdict(src).ok
    assert verdict(src, src).ok
    assert verdict(src, source_reciprocity=e_src).ok
    worse = skewed(3.0)
    assert reciprocity_error(worse) > RECIPROCITY_GROWTH * e_src
    bad = verdict(worse, src)
    assert not bad.ok and "reciprocity" in bad.messages[0]
    assert bad.reciprocity_tolerance == pytest.approx(RECIPROCITY_GROWTH * e_src)
    # energy: the albedo of the table itself, whatever the source
    assert not verdict(constant(0.4), constant(0.1)).ok  # 0.4 pi > 1
    assert verdict(constant(0.3), constant(0.31)).ok


@pytest.mark.parametrize("name, params", [
    ("ggx", {"diffuse": (0.02, 0.5, 0.02), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}),
    ("ggx", {"diffuse": 0.0, "specular": 1.0, "roughness": 0.02}),
    ("ashikhmin_shirley", {"diffuse": (0.3, 0.2, 0.1), "specular": 0.05, "exponent": 2000.0}),
    ("abc", {"diffuse": (0.1, 0.1, 0.2), "A": (0.5, 0.4, 0.3), "B": 800.0, "C": 0.8,
             "ior": 1.6}),
])
def test_model_albedo_from_the_kernels_equals_the_model_formula(name, params):
    """model_albedo evaluates lobe models with the edit kernels: the same quadrature sum as
    albedo() of Model.evaluate, to rounding, at any incident angles."""
    m = MODELS[name]
    p = m.check(params)
    for theta in (THETA_I, np.radians([0.0, 33.0, 89.0])):
        want = albedo(lambda wi, wo: m.evaluate(p, wi, wo), theta)
        np.testing.assert_allclose(model_albedo(m, p, theta), want, rtol=1e-8, atol=1e-15)


def test_hemispherical_albedo_against_lambert_and_a_fine_grid():
    from brdf_usd.physics import hemispherical_albedo, incidence_quadrature

    _, weight = incidence_quadrature()
    assert weight.sum() == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(hemispherical_albedo(LAMBERT, {"diffuse": (0.8, 0.5, 0.2)}),
                               [0.8, 0.5, 0.2], atol=1e-12)
    # rho = cos_o^k has albedo 2 pi / (k + 2) at every incident angle, so its average is that
    np.testing.assert_allclose(hemispherical_albedo(cosine_power(2)), np.pi / 2, rtol=1e-3)
    # a smooth GGX lobe and its Schlick grazing rise, against a 0.25 degree midpoint grid
    t = np.radians(np.arange(0.125, 90.0, 0.25))
    w = np.sin(2 * t) * np.radians(0.25)
    for p in ({"diffuse": 0.2, "specular": 0.04, "roughness": 0.05},
              {"diffuse": 0.0, "specular": 0.0, "roughness": 0.01}):
        ref = w @ model_albedo(MODELS["ggx"], p, t)
        np.testing.assert_allclose(hemispherical_albedo("ggx", p), ref, rtol=1e-3)
