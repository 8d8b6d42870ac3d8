"""The residual transfers (brdf_usd.edit.transfer) against formulas worked by hand, their promises
(identity, equal to additive where the measurement equals the fit, never black), the kernels
against numpy on a full MERL table, and bad input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from brdf_usd.edit import EditSession, edit
from brdf_usd.edit.transfer import (
    EPS_REL,
    NOISE_LOG,
    TAU,
    TRANSFERS,
    TRUST_MIN,
    check_eps,
    check_transfer,
    eps_for,
    shape_params,
    tau_for,
    transfer,
)
from brdf_usd.errors import ParameterValueError
from brdf_usd.measured.merl import N_BINS, MerlBrdf
from brdf_usd.models import MODELS

from .fakes import NORMAL, TableBrdf, ggx_at_normal, make_fit

FIT = {"diffuse": (0.2, 0.3, 0.4), "specular": (0.5, 0.5, 0.5), "roughness": 0.5}


def by_hand(kind, c, f, e, eps, tau, es=None):
    """The module docstring's formulas, written out with g (not the kernels' one-division form),
    before the energy renormalisation; ``es`` the model at the edited lobe with the fit's
    colours (default ``f``: a colour-only edit)."""
    if kind == "additive":
        return np.maximum(c + e - f, np.minimum(c, 0.0))
    g = (e + eps) / (f + eps)
    if kind == "ratio":
        return c * g
    es = f if es is None else es
    h = (e + eps) / (es + eps)
    u = np.maximum(e + (c - f) * g, 0.5 * c * g)
    w = 1.0 / (1.0 + (h - 1.0) ** 2 / (h * tau**2))
    return e + w * (u - e)


def test_single_coefficient_by_hand_for_every_transfer():
    s = np.array([[2.0, 3.0, 4.0]])
    c = np.array([[1.6, 0.5, 3.0]])  # R and B above the fit, G far below it
    m = TableBrdf(NORMAL, NORMAL, c, True, s)
    rho_f = ggx_at_normal(**FIT)[None]
    edited = {"roughness": 1.0, "specular": (0.5, 0.5, 0.9)}
    rho_e = ggx_at_normal(FIT["diffuse"], edited["specular"], 1.0)[None]
    eps = eps_for("ggx", FIT)
    # eps is EPS_REL of the fit's albedo at normal incidence over pi, per channel
    from brdf_usd.physics import model_albedo

    a0 = model_albedo(MODELS["ggx"], MODELS["ggx"].check(FIT), np.array([0.0]))[0]
    assert np.allclose(eps, EPS_REL * a0 / math.pi, rtol=1e-12)
    # the edited lobe with the fit's colours, by hand
    rho_s = ggx_at_normal(FIT["diffuse"], FIT["specular"], 1.0)[None]
    assert shape_params("ggx", FIT, edited) == MODELS["ggx"].check({**FIT, "roughness": 1.0})
    # one sample at the normal, on node 0: the renormalisation divides the transfer by how far
    # the lobe change alone, carried by the ratio c g_s, departs from the model's own change
    # es / f on the same samples
    g_s = (rho_s + eps) / (rho_f + eps)
    renorm = (rho_s / rho_f) / g_s
    for kind in TRANSFERS:
        want = by_hand(kind, c, s * rho_f, s * rho_e, s * eps, 0.3, s * rho_s)
        if kind == "auto":
            want = want * renorm
        for kernels in (True, False):
            ed = EditSession(m, "ggx", FIT, kernels=kernels, transfer=kind, fit_error=None)
            ed.__dict__["_tau"] = 0.3  # pin the material's tau: tau_for is tested below
            if kind == "auto":  # the material's tau, whatever the edit
                assert ed.tau_for(edited) == 0.3 == ed.tau_for({"specular": (0.1, 0.2, 0.3)})
                assert ed.energy_factors({"specular": (0.1, 0.2, 0.3)}) is None
            else:
                assert ed.energy_factors(edited) is None
            got = ed.apply(edited).coefficients
            assert np.allclose(got, want, rtol=1e-12, atol=1e-15), kind
    # the additive transfer clamps G at 0; ratio and auto keep every coefficient above 0
    assert by_hand("additive", c, s * rho_f, s * rho_e, 0, 0)[0, 1] == 0.0
    for kind in ("ratio", "auto"):
        assert np.all(by_hand(kind, c, s * rho_f, s * rho_e, s * eps, 0.3) > 0)


def test_tau_from_the_fit_error():
    assert tau_for(None) == TAU
    assert tau_for(NOISE_LOG) == TAU * TRUST_MIN == tau_for(NOISE_LOG / 2) == tau_for(0.0)
    assert tau_for(2 * NOISE_LOG) == pytest.approx(TAU * 0.75)
    assert tau_for(1e9) == pytest.approx(TAU)
    # tau = 0: the parametric result wherever the model changes, the measurement where not
    c, f, e = np.array([1.0, 2.0, 3.0]), np.array([1.5, 2.0, 1.0]), np.array([0.5, 2.0, 2.0])
    got = transfer("auto", c, f, e, 1e-6, 0.0)
    assert got[0] == 0.5 and got[1] == 2.0 and got[2] == 2.0


def test_zero_edit_is_the_identity_bit_for_bit():
    rng = np.random.default_rng(1)
    n = 200
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    c = rng.uniform(-0.01, 2.0, (n, 3))
    m = TableBrdf(wi, wo, c, rng.random((n, 3)) > 0.1, rng.uniform(0.5, 2.0, (n, 3)))
    for kind in TRANSFERS:
        for kernels in (True, False):
            ed = EditSession(m, "ggx", FIT, kernels=kernels, transfer=kind, fit_error=0.02)
            assert ed.apply({}).to_bytes() == m.to_bytes()
            assert ed.apply(dict(FIT), "auto").to_bytes() == m.to_bytes()
            assert ed.clamped_fraction({}) == 0.0
        # the formula itself is the identity at e == f, without the editor's shortcut
        f = rng.uniform(0.0, 3.0, (n, 3))
        assert np.array_equal(transfer(kind, c.clip(0), f, f, 1e-4, 0.4), c.clip(0))


def test_auto_equals_additive_where_the_measurement_equals_the_fit():
    """c = s rho_fit: the auto transfer gives s rho_edit, the additive result, for any edit
    (so also to first order for an infinitesimal one)."""
    rng = np.random.default_rng(2)
    n = 500
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]) + 0.05, np.abs(wo[:, 2]) + 0.05
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    s = rng.uniform(0.5, 2.0, (n, 3))
    c = s * MODELS["ggx"].evaluate(FIT, wi, wo)
    m = TableBrdf(wi, wo, c, True, s)
    for edited in ({"roughness": 0.5 * (1 + 1e-7)}, {"roughness": 0.3},
                   {"specular": (0.1, 0.6, 0.9), "roughness": 0.7}):
        add = EditSession(m, "ggx", FIT, transfer="additive").coefficients(edited)
        for kernels in (True, False):
            auto = EditSession(m, "ggx", FIT, transfer="auto", kernels=kernels,
                               fit_error=0.05).coefficients(edited)
            # a lobe edit's energy factors are 1 to the order of eps (EPS_REL, the ratio's eps)
            # where the measurement equals the fit
            assert np.allclose(auto, add, rtol=5 * EPS_REL, atol=0.0)


def test_ratio_and_auto_never_black_out_a_measured_coefficient():
    rng = np.random.default_rng(3)
    c = 10.0 ** rng.uniform(-9, 1, 200_000)
    f = 10.0 ** rng.uniform(-9, 2, c.size)
    e = np.where(rng.random(c.size) < 0.1, 0.0, 10.0 ** rng.uniform(-12, 2, c.size))
    for kind in ("ratio", "auto"):
        for tau in (0.0, 0.2, TAU, 5.0):
            t = transfer(kind, c, f, e, 1e-6, tau)
            assert np.all(np.isfinite(t)), (kind, tau)
            # tau = 0 is the parametric result where the model changes: 0 only where it is 0
            assert np.all((t > 0) | ((tau == 0) & (e == 0))), (kind, tau)
    assert np.mean(transfer("additive", c, f, e, 0, 0) == 0) > 0.2  # the failure it replaces


@pytest.fixture(scope="module")
def merl_table():
    """A full synthetic MERL table: GGX with a multiplicative 'measured detail' the model lacks."""
    m0 = MerlBrdf(np.zeros((3, N_BINS)))
    wi, wo = m0.directions
    truth = {"diffuse": (0.02, 0.01, 0.005), "specular": (0.9, 0.6, 0.3), "roughness": 0.35}
    theta_d = np.arccos(np.clip(np.sum(wi * (wi + wo), axis=1)
                                / np.maximum(np.linalg.norm(wi + wo, axis=1), 1e-12), -1, 1))
    detail = 1.0 + 0.4 * np.cos(3 * theta_d)[:, None]  # below the fit at some angles
    rho = MODELS["ggx"].evaluate(truth, wi, wo) * detail
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    return MerlBrdf.from_values(np.clip(rho, 0, None), valid), truth


@pytest.mark.parametrize("kind", TRANSFERS)
@pytest.mark.slow
def test_kernels_match_numpy_on_a_merl_table(merl_table, kind):
    m, truth = merl_table
    edits = [{"roughness": 0.2}, {"specular": (0.3, 0.6, 0.9)},
             {"roughness": 0.5, "diffuse": (0.1, 0.1, 0.1)}]
    fast = EditSession(m, "ggx", truth, transfer=kind, fit_error=0.02)
    slow = EditSession(m, "ggx", truth, transfer=kind, fit_error=0.02, kernels=False)
    serial = EditSession(m, "ggx", truth, transfer=kind, fit_error=0.02, parallel=False)
    n = len(m.coefficients)
    valid = np.broadcast_to(np.asarray(m.valid).reshape(n, -1), (n, 3))
    for p in edits:
        for b in (0.0, 0.4):
            want = slow.coefficients(p, b)
            for ed in (fast, serial):
                got = ed.coefficients(p, b)
                assert np.allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
                assert np.array_equal(got[~valid], np.asarray(m.coefficients)[~valid])
        assert fast.clamped_fraction(p) == pytest.approx(slow.clamped_fraction(p), rel=1e-9)
    # a reused buffer (colour pass into the previous result) gives the same bytes as a new one
    a = fast.apply(edits[1]).to_bytes()
    fast.apply(edits[0])
    assert fast.apply(edits[1]).to_bytes() == a


def test_lost_fraction_reacts_to_the_transfer(merl_table):
    """The auto blend's signal: what the transfer changes of the residual. Additive: what the
    clamp removes; ratio and auto: grows with the edit from 0."""
    m, truth = merl_table
    for kind in ("ratio", "auto"):
        ed = EditSession(m, "ggx", truth, transfer=kind, fit_error=0.02)
        f = [ed.clamped_fraction({"roughness": r}) for r in (0.35, 0.33, 0.3, 0.25, 0.15)]
        assert f[0] == 0.0 and all(a < b for a, b in itertools.pairwise(f))
    add = EditSession(m, "ggx", truth, transfer="additive")
    u = add._unclamped(add.edited({"roughness": 0.15}))[0]
    a = add.arrays
    gap = np.where(a.valid, np.maximum(0.0, -u) * a.weights / a.s, 0.0).sum()
    assert add.clamped_fraction({"roughness": 0.15}) == pytest.approx(gap / a.energy, rel=1e-9)


def test_front_function_takes_the_transfer_and_the_fit_error(merl_table):
    m, truth = merl_table
    fit = make_fit("ggx", truth)
    fit.errors["log"] = NOISE_LOG / 2  # a residual at the noise level: the least trust
    out = edit(m, fit, {"roughness": 0.2})  # default: auto
    pinned = EditSession(m, "ggx", truth, fit_error=NOISE_LOG / 2)
    assert pinned._tau == TAU * TRUST_MIN == pinned.tau_for({"roughness": 0.2})
    assert np.array_equal(out.coefficients, pinned.coefficients({"roughness": 0.2}))
    ratio = edit(m, fit, {"roughness": 0.2}, transfer="ratio")
    assert not np.allclose(ratio.coefficients, out.coefficients)


@pytest.mark.parametrize("bad", ["multiply", "", None, 3, "ratio "])
def test_unknown_transfer_lists_the_valid_ones(bad, merl_table):
    if bad == "ratio ":  # surrounding blanks are forgiven
        assert check_transfer(bad) == "ratio"
        return
    with pytest.raises(ParameterValueError, match="valid transfers"):
        check_transfer(bad)
    m, truth = merl_table
    with pytest.raises(ParameterValueError, match="valid transfers"):
        EditSession(m, "ggx", truth, transfer=bad)


@pytest.mark.parametrize("bad", [-1e-4, float("nan"), float("inf"), "x", None, True])
def test_bad_eps_is_refused(bad, merl_table):
    with pytest.raises(ParameterValueError, match="eps"):
        check_eps(bad)
    m, truth = merl_table
    with pytest.raises(ParameterValueError, match="eps"):
        edit(m, make_fit("ggx", truth), {"roughness": 0.2}, eps=bad)


def test_the_fit_error_estimate_matches_the_fit_metric(merl_table):
    """An editor made without the fit's error estimates it on the strided samples (tau)."""
    from brdf_usd.fit import fit_errors

    m, truth = merl_table
    for params in (truth, {**truth, "roughness": 0.5}):
        est = EditSession(m, "ggx", params, prepare=False)._log_error()
        assert est == pytest.approx(fit_errors(m, "ggx", params)["log"], rel=0.05)
    assert EditSession(m, "ggx", truth, prepare=False)._tau == tau_for(
        EditSession(m, "ggx", truth, prepare=False)._log_error())
