"""The energy renormalisation of the auto transfer (brdf_usd.edit.energy) and what an edit keeps
(brdf_usd.edit.measures), on synthetic materials with known answers: a material that is the model
times a smooth residual, edited in roughness, keeps its residual's size, changes its albedo per
incident angle as the model does, and stays reciprocal."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.edit import EditSession
from brdf_usd.edit.energy import (
    NODES,
    P_MIN,
    Renormaliser,
    compose,
    energy_factor,
    half_cos,
    hat_position,
    node_energies,
    peak_factors,
)
from brdf_usd.edit.measures import energy, retention
from brdf_usd.measured.merl import N_BINS, MerlBrdf
from brdf_usd.models import MODELS

from .fakes import TableBrdf

TRUTH = {"diffuse": (0.05, 0.04, 0.03), "specular": (0.6, 0.5, 0.4), "roughness": 0.4}


@pytest.fixture(scope="module")
def detailed():
    """GGX times a smooth residual in theta_d that the model lacks (1 +- 0.3)."""
    m0 = MerlBrdf(np.zeros((3, N_BINS)))
    wi, wo = m0.directions
    h = wi + wo
    cos_d = np.sum(wi * h, axis=1) / np.maximum(np.linalg.norm(h, axis=1), 1e-12)
    detail = 1.0 + 0.3 * np.cos(4 * np.arccos(np.clip(cos_d, -1, 1)))[:, None]
    rho = MODELS["ggx"].evaluate(TRUTH, wi, wo) * detail
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    return MerlBrdf.from_values(np.clip(rho, 0, None), valid)


def test_hat_positions_interpolate_the_nodes():
    theta = np.linspace(0.0, np.pi / 2, NODES)
    j, t = hat_position(np.cos(theta))
    assert np.allclose(j + t, np.arange(NODES), atol=1e-9)  # on the nodes
    q = np.linspace(1.0, 2.0, NODES)[:, None] * np.ones(3)
    r = Renormaliser(np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 1.0]]), np.ones((3, 1)))
    for kernels in (True, False):
        r.kernels = kernels
        assert np.allclose(r.scale(np.full((3, 1), 2.0), compose(q)), 2.0)  # q(0)^2 p(0) = 1
        assert np.allclose(r.scale(np.full((3, 1), 2.0), compose(p=q)), 2.0)
    q = np.arange(NODES * 3, dtype=float).reshape(NODES, 3) + 1.0
    d = np.stack([np.sin(theta), 0 * theta, np.cos(theta)], -1)
    up = np.array([0.0, 0.0, 1.0])
    # at the nodes: q(theta_i) q(0); p of the half vector, theta / 2 from the normal
    assert np.allclose(energy_factor(compose(q), d, up), q * q[0], rtol=1e-9)
    mirror = d * [-1.0, -1.0, 1.0]
    assert np.allclose(energy_factor(compose(p=q), d, mirror), q[0], rtol=1e-9)  # theta_h = 0
    assert np.allclose(half_cos(d, up), np.cos(theta / 2))


def test_peak_factors_meet_the_target_where_the_energy_is():
    rng = np.random.default_rng(3)
    n = 4000
    cos_h = rng.uniform(0.0, 1.0, n)
    weights = rng.uniform(0.5, 1.5, n)
    lobe = np.exp(-((1.0 - cos_h) / 0.02))  # a specular peak at theta_h = 0
    energy = weights[:, None] * (0.05 + lobe[:, None] * [1.0, 2.0, 0.5])
    total = energy.sum(axis=0)
    target = total * [0.9, 1.2, 1.0]
    e_n, w_n = node_energies(energy, cos_h), node_energies(weights, cos_h)
    p = peak_factors(e_n, w_n, target)
    j, t = hat_position(cos_h)

    def scaled(p):
        return (energy * (p[j] * (1 - t)[:, None] + p[j + 1] * t[:, None])).sum(axis=0)

    np.testing.assert_allclose(scaled(p), target, rtol=1e-9)  # exact
    assert np.allclose(p[:, 2], 1.0)  # no change asked: none made
    np.testing.assert_allclose(p[:, 1], 1.2, rtol=1e-9)  # energy short of it: uniform
    assert p[0, 0] < 0.9  # energy above it: the peak carries the change ...
    # ... and off the lobe, where the energy per solid angle is 5% of the peak's, 5% as much
    assert abs(np.log(p[-1, 0])) < 0.1 * abs(np.log(p[0, 0]))
    assert np.all(np.diff(p[:, 0]) >= 0)
    # mu >= -1 per round: a brighter half-vector angle stays brighter
    r = node_energies(energy, cos_h)[:, 0] / node_energies(weights, cos_h)
    order = np.argsort(r)
    assert np.all(np.diff((r * p[:, 0])[order]) >= -1e-12 * r.max())
    # far past one round's reach: more rounds, then uniform past P_MIN; still exact
    for scale in (0.3, 0.01):
        p = peak_factors(e_n, w_n, total * scale)
        np.testing.assert_allclose(scaled(p), total * scale, rtol=1e-9)
        assert np.all(np.diff((r * p[:, 0])[order]) >= -1e-12 * r.max())
    assert P_MIN < 1.0


@pytest.mark.slow
def test_roughness_edit_changes_the_albedo_as_the_model_and_keeps_the_residual(detailed):
    m = detailed
    ed = EditSession(m, "ggx", TRUTH, fit_error=0.05)
    a = ed.arrays
    ws = np.where(a.valid, a.weights / a.s, 0.0)  # projected-solid-angle energy per unit

    def total(x):
        return np.where(a.valid, ws * x, 0.0).sum(axis=1)

    for factor in (0.5, 2.0):
        p = ed.edited({"roughness": TRUTH["roughness"] * factor})
        t = ed.coefficients(p).T
        f = a.c - a.residual
        e = a.s * ed.model.evaluate(p, a.wi, a.wo).T
        # per channel: A_T / A_c = A_e / A_f, summed over the table's samples
        got = total(t) / total(a.c)
        want = total(e) / total(f)
        assert np.allclose(got, want, rtol=0.005), factor
        # and through the table's own lookup against the model's quadrature, hemispherically
        assert energy(m, m.replace(t.T), "ggx", TRUTH, p) == pytest.approx(1.0, abs=0.02)
        # the residual is a smooth factor: the edit keeps it (retention 1 up to the energy
        # factors), and the ratio transfer alone keeps it as it is
        eps = (a.s * a.eps_rho[:, None]).T
        ret = retention(a.c.T, f.T, e.T, t.T, a.valid.T, m.weights, a.wi, a.wo, eps)
        assert 0.7 <= ret <= 1.3, (factor, ret)  # the goal of issue 16
        ratio = EditSession(m, "ggx", TRUTH, transfer="ratio").coefficients(p)
        assert retention(a.c.T, f.T, e.T, ratio, a.valid.T, m.weights, a.wi, a.wo,
                         eps) == pytest.approx(1.0, abs=0.01)  # to the order of eps


def test_the_renormalised_edit_stays_reciprocal():
    rng = np.random.default_rng(3)
    n = 400
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]) + 0.05, np.abs(wo[:, 2]) + 0.05
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    wi, wo = np.concatenate([wi, wo]), np.concatenate([wo, wi])  # every pair and its swap
    detail = 1.0 + 0.3 * np.cos(5 * (wi[:, 2] * wo[:, 2]))[:, None]  # symmetric
    c = MODELS["ggx"].evaluate(TRUTH, wi, wo) * detail
    m = TableBrdf(wi, wo, c, True, np.ones((2 * n, 1)))
    for kernels in (True, False):
        ed = EditSession(m, "ggx", TRUTH, kernels=kernels, fit_error=0.05)
        t = ed.coefficients({"roughness": 0.2})
        assert ed.energy_factors({"roughness": 0.2}) is not None
        assert not np.allclose(ed.energy_factors({"roughness": 0.2}), 1.0)
        assert np.allclose(t[:n], t[n:], rtol=1e-12)  # T(wi, wo) = T(wo, wi)


def test_colour_only_and_zero_edits_are_not_renormalised(detailed):
    ed = EditSession(detailed, "ggx", TRUTH, fit_error=0.05)
    assert ed.energy_factors({"specular": (0.3, 0.5, 0.7)}) is None
    assert ed.energy_factors({}) is None
    assert ed.coefficients({}) is ed.arrays.c.T or np.shares_memory(
        ed.coefficients({}), ed.arrays.c)


@pytest.mark.slow
def test_real_gold_roughness_edit_keeps_its_detail_and_energy(merl_from_nbrdf):
    """gold-metallic-paint (the issue's example), roughness 0.56 -> x0.5: the default keeps the
    measured detail (retention 0.7-1.3; the earlier auto kept 0.03) and changes the table's
    brightness as the model's (within 5%), and the edited table stays plausible."""
    import brdf_usd
    from brdf_usd.physics import verdict

    m = brdf_usd.load(merl_from_nbrdf("gold-metallic-paint"))
    fit = brdf_usd.fit(m, model="ggx", metric="log")
    p = {"roughness": fit.params["roughness"] * 0.5}
    ed = EditSession(m, "ggx", fit.params, fit_error=fit.errors["log"])
    a = ed.arrays
    e = a.s * ed.model.evaluate(ed.edited(p), a.wi, a.wo).T
    t = ed.coefficients(p)
    ret = retention(a.c.T, (a.c - a.residual).T, e.T, t, a.valid.T, m.weights, a.wi, a.wo,
                    (a.s * a.eps_rho[:, None]).T)
    assert 0.7 <= ret <= 1.3
    edited = m.replace(t)
    assert energy(m, edited, "ggx", fit.params, ed.edited(p)) == pytest.approx(1.0, abs=0.05)
    if verdict(m).ok:
        assert verdict(edited, m).ok


# -- energy per incident slice (RGL) -----------------------------------------------------------


def test_slice_target_is_the_issue_formula_worked_by_hand():
    from brdf_usd.edit.energy import slice_target

    ac, af = np.array([[0.5, 0.4, 0.3]]), np.array([[0.4, 0.4, 0.6]])
    # a lobe edit (es = e): A_c A_e / A_f
    ae = np.array([[0.44, 0.2, 0.3]])
    assert np.allclose(slice_target(ac, af, ae, ae), [[0.55, 0.2, 0.15]])
    # a colour edit (es = f): A_c + (A_e - A_f)
    assert np.allclose(slice_target(ac, af, ae, af), [[0.54, 0.2, 0.0]])
    # no edit: A_c; no fitted energy: no constraint
    assert np.allclose(slice_target(ac, af, af, af), ac)
    assert np.isnan(slice_target(ac, np.zeros((1, 3)), ae, ae)).all()


def test_balance_meets_every_angle_with_a_reciprocal_factor():
    """A node matrix with known energies: the balanced q reproduces each angle's target,
    q(theta_i) q(theta_o) is symmetric by construction, and a uniform x4 target gives q = 2."""
    from brdf_usd.edit.energy import balance

    rng = np.random.default_rng(3)
    theta = np.radians([0.0, 20.0, 45.0, 60.0, 80.0])
    m = rng.uniform(0.5, 1.5, (3, len(theta), NODES)) / NODES
    js, ts = hat_position(np.cos(theta))

    def energies(q):
        qi = q[js] * (1 - ts)[:, None] + q[js + 1] * ts[:, None]
        return qi * np.einsum("ctn,nc->tc", m, q)

    e1 = energies(np.ones((NODES, 3)))
    assert np.allclose(balance(m, 4.0 * e1, theta), 2.0, rtol=1e-4)
    target = e1 * np.linspace(0.6, 1.4, len(theta))[:, None] * np.array([1.0, 0.8, 1.2])
    q = balance(m, target, theta)
    np.testing.assert_allclose(energies(q), target, rtol=1e-3)
    nan = target.copy()
    nan[2] = np.nan  # an angle without a constraint keeps what its neighbours give it
    np.testing.assert_allclose(np.delete(energies(balance(m, nan, theta)), 2, 0),
                               np.delete(target, 2, 0), rtol=1e-3)


@pytest.fixture(scope="module")
def rgl_detailed(detailed):
    """The detailed synthetic material written as an RGL file (samples per incident slice)."""
    from brdf_usd.measured.rgl.writer import resample

    return resample(detailed, theta_i=np.radians([0.0, 20.0, 40.0, 55.0, 70.0, 85.0]),
                    resolution=32)


@pytest.mark.parametrize("edit", [{"roughness": 0.2}, {"roughness": 0.7},
                                  {"specular": (0.2, 0.5, 0.8)}])
def test_an_rgl_edit_keeps_its_energy_on_every_incident_slice(rgl_detailed, edit):
    """The edited table's albedo at each of its slices, integrated through its own
    reconstruction by the verdict's quadrature, is the target (A_c A_e / A_f for a lobe
    edit, A_c + A_e - A_f for a colour edit), the models' by their own quadrature."""
    from brdf_usd.physics import albedo, model_albedo

    model = MODELS["ggx"]
    fit = model.check(TRUTH)
    p = model.check(edit, fit)
    session = EditSession(rgl_detailed, model, fit)
    theta = rgl_detailed.incident_slices
    ac, af, ae = albedo(rgl_detailed, theta), *(model_albedo(model, x, theta) for x in (fit, p))
    want = ac * ae / af if "roughness" in edit else ac + ae - af
    got = albedo(session.apply(p), theta)
    np.testing.assert_allclose(got[:-1], want[:-1], rtol=0.01)
    # at 85 degrees the reconstruction also reads the unmeasured samples past the horizon,
    # which an edit leaves as they are
    np.testing.assert_allclose(got[-1], want[-1], rtol=0.025)
    assert session.energy_factors(p) is not None  # the previews get the same factors


@pytest.mark.slow
def test_an_angle_never_reflects_far_more_than_its_share_under_a_widened_lobe():
    """A residual that is large at grazing incidence (as a measurement's noisy grazing samples
    are), multiplied by the gain of a widened lobe there, is capped angle by angle at
    ANGLE_TOLERANCE above that angle's share of the edit's energy, and the table stays
    plausible; the total still changes exactly as the model's."""
    from brdf_usd.edit.energy import NODES
    from brdf_usd.physics import albedo, model_albedo, verdict

    m0 = MerlBrdf(np.zeros((3, N_BINS)))
    wi, wo = m0.directions
    # reciprocal, where both directions graze, and off the sharp lobe
    grazing = 0.05 * ((1.0 - wi[:, 2]) * (1.0 - wo[:, 2]))[:, None] ** 2
    sharp = {**TRUTH, "diffuse": (0.0, 0.0, 0.0), "roughness": 0.1}  # a metal
    rho = MODELS["ggx"].evaluate(sharp, wi, wo) + grazing
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    m = MerlBrdf.from_values(np.clip(rho, 0, None), valid)
    model = MODELS["ggx"]
    fit = model.check(sharp)
    p = model.check({"roughness": 0.25}, fit)
    session = EditSession(m, model, fit, fit_error=0.05)
    table = session.apply(p)
    theta = np.radians(np.arange(0.0, 86.0, 5.0))
    share = albedo(m, theta) * model_albedo(model, p, theta) / model_albedo(model, fit, theta)
    got = albedo(table, theta)
    assert np.all(got <= 1.3 * share), np.round(got / share, 3)  # tolerance 0.25, estimate 5%
    k = session.energy_factors(p)
    assert k[:NODES].min() < 0.99 and k[:NODES].max() <= 1.0  # capped, never raised
    assert verdict(table, m).ok
    assert energy(m, table, "ggx", fit, p) == pytest.approx(1.0, abs=0.03)


def test_node_tensor_contracts_to_the_scaled_energy():
    """sum_k x_k q(theta_i) q(theta_o) p(theta_h) is a contraction of the node tensor, exactly
    (the factor is multilinear in the hat weights), by the numba pass as by numpy."""
    from brdf_usd.edit.energy import interpolate, node_tensor, sample_nodes

    rng = np.random.default_rng(8)
    wi, wo = (np.array(_hemisphere(rng, 500)) for _ in range(2))
    x = rng.uniform(0.0, 1.0, (3, 500))
    q, p = rng.uniform(0.5, 1.5, (2, NODES, 3))
    nodes = sample_nodes(wi, wo)
    (ji, ti), (jo, to), (jh, th) = nodes
    want = (x * interpolate(q, ji, ti) * interpolate(q, jo, to)
            * interpolate(p, jh, th)).sum(axis=1)
    for kernels in (False, True):
        h = node_tensor(x, nodes, kernels)
        got = np.einsum("cabn,ac,bc,nc->c", h, q, q, p)
        np.testing.assert_allclose(got, want, rtol=1e-12)


def _hemisphere(rng, n):
    z = rng.uniform(0.0, 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def test_the_renormaliser_scales_at_the_sampling_s_hat_positions():
    from brdf_usd.edit.energy import Renormaliser

    # in the plane phi = 0: theta_i = 2.25 steps of the node grid, theta_o = 4.5 steps on the
    # same side, so theta_h = (theta_i + theta_o) / 2 = 3.375 steps; and both at the pole
    step = 0.5 * np.pi / (NODES - 1)
    a, b = 2.25 * step, 4.5 * step
    wi = np.array([[np.sin(a), 0.0, np.cos(a)], [0.0, 0.0, 1.0]])
    wo = np.array([[np.sin(b), 0.0, np.cos(b)], [0.0, 0.0, 1.0]])
    r = Renormaliser(wi, wo, np.ones((3, 2), bool))
    for (j, t), want in zip(((r.ji, r.ti), (r.jo, r.to), (r.jh, r.th)),
                            ((2, 0.25), (4, 0.5), (3, 0.375)), strict=True):
        assert j[0] == want[0] and t[0] == pytest.approx(want[1], abs=1e-9)
        assert j[1] == 0 and t[1] == 0.0  # theta = 0: on the first node
        assert not j.flags.writeable and not t.flags.writeable  # one kernel specialisation
    rng = np.random.default_rng(9)
    wi, wo = _hemisphere(rng, 3000), _hemisphere(rng, 3000)
    r = Renormaliser(wi, wo, np.ones((3, 3000), bool))
    x = rng.uniform(0.0, 1.0, (3, 3000))
    np.testing.assert_allclose(r.scale(x, np.ones((2 * NODES, 3))), x, rtol=1e-15)  # factors 1
    k = np.ones((2 * NODES, 3))
    k[NODES:] = 2.0  # p(theta_h) = 2 everywhere: every measured, positive value doubles
    np.testing.assert_allclose(r.scale(x, k), 2.0 * x, rtol=1e-15)
