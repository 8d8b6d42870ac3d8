"""The energy renormalisation of the auto transfer (brdf_usd.edit.energy) and what an edit keeps
(brdf_usd.edit.measures), on synthetic materials with known answers: a material that is the model
times a smooth residual, edited in roughness, keeps its residual's size, changes its albedo per
incident angle as the model does, and stays reciprocal."""

from __future__ import annotations

import numpy as np
import pytest

from brdf_usd.edit import EditSession
from brdf_usd.edit.energy import NODES, Renormaliser, energy_factor, hat_position, solve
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


def test_solve_meets_its_target_on_a_small_matrix():
    rng = np.random.default_rng(0)
    m = rng.uniform(0.1, 1.0, (NODES, NODES, 3))
    m = m + m.transpose(1, 0, 2)
    target = m.sum(axis=1) * rng.uniform(0.5, 2.0, (NODES, 3))
    q = solve(m, target, iterations=200)
    assert np.allclose(q * np.einsum("abc,bc->ac", m, q), target, rtol=1e-9)
    assert np.array_equal(solve(m, m.sum(axis=1)), np.ones((NODES, 3)))  # nothing to change


def test_hat_positions_interpolate_the_nodes():
    theta = np.linspace(0.0, np.pi / 2, NODES)
    j, t = hat_position(np.cos(theta))
    q = np.arange(NODES * 3, dtype=float).reshape(NODES, 3)
    k = energy_factor(q, np.stack([np.sin(theta), 0 * theta, np.cos(theta)], -1),
                      np.array([0.0, 0.0, 1.0]))
    assert np.allclose(k, q * q[0], rtol=1e-9)  # at the nodes: q(theta_i) q(0)


@pytest.mark.slow
def test_roughness_edit_changes_the_albedo_as_the_model_and_keeps_the_residual(detailed):
    m = detailed
    ed = EditSession(m, "ggx", TRUTH, fit_error=0.05)
    a = ed.arrays
    r = Renormaliser(a.wi, a.wo, a.weights, a.s_compact, a.valid, a.c)
    for factor in (0.5, 2.0):
        p = ed.edited({"roughness": TRUTH["roughness"] * factor})
        t = ed.coefficients(p).T
        f = a.c - a.residual
        e = a.s * ed.model.evaluate(p, a.wi, a.wo).T
        # per incident angle and channel: A_T / A_c = A_e / A_f on the table's samples
        got = r.matrix(t).sum(axis=1) / r.albedo_c
        want = r.matrix(e).sum(axis=1) / r.matrix(f).sum(axis=1)
        live = r.albedo_c > 1e-6 * r.albedo_c.max()
        assert np.allclose(got[live], want[live], rtol=0.01), factor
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
