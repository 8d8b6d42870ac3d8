"""brdf_usd.fit: metrics against hand-worked values, solver pieces, known parameters recovered."""

from __future__ import annotations

import importlib
import json
import math

import numpy as np
import pytest

import brdf_usd
from brdf_usd.errors import ParameterValueError, UnknownModelError
from brdf_usd.measured.merl import N_BINS, MerlBrdf, bin_directions
from brdf_usd.models import MODELS
from brdf_usd.models.base import Model

from .fakes import TableBrdf

F = importlib.import_module("brdf_usd.fit")
FM = importlib.import_module("brdf_usd.fit.metrics")
FP = importlib.import_module("brdf_usd.fit.problem")
FS = importlib.import_module("brdf_usd.fit.sampling")
FV = importlib.import_module("brdf_usd.fit.solver")

#: Plausible parameters (directional albedo at most 0.94, 0.45 and 0.22 at every angle), so the
#: energy-constrained fit can recover them.
TRUTH = {
    "ggx": {"diffuse": (0.05, 0.06, 0.02), "specular": (0.9, 0.55, 0.25), "roughness": 0.3},
    "ashikhmin_shirley": {
        "diffuse": (0.35, 0.2, 0.1), "specular": (0.05, 0.05, 0.06), "exponent": 400.0,
    },
    # Löw et al.'s published fit of gold-metallic-paint
    "abc": {
        "diffuse": (0.009164, 0.005649, 0.000424), "A": (1.68563, 1.147257, 0.418757),
        "B": 53.738525, "C": 1.51173, "ior": 9.031934,
    },
}


def _dir(theta_deg, phi_deg=0.0):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return [math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)]


@pytest.fixture(scope="module")
def tiny():
    wi = [_dir(10), _dir(40, 30), _dir(60, 200), _dir(85), _dir(20)]
    wo = [_dir(30, 180), _dir(50, 90), _dir(20, 10), _dir(10), _dir(70, 45)]
    rho = [[0.2, 0.1, 0.05], [0.3, 0.2, 0.1], [0.1, 0.4, 0.2], [5.0, 5.0, 5.0], [0.7, 0.6, 0.5]]
    weights = [0.5, 1.0, 2.0, 1.0, 1.5]
    valid = [[1, 1, 1], [1, 0, 1], [1, 1, 1], [1, 1, 1], [0, 0, 0]]
    return TableBrdf.from_rho(wi, wo, rho, weights, valid), wi, wo, rho, weights, valid


def test_metrics_match_hand_worked_values(tiny):
    m, wi, wo, rho, weights, valid = tiny
    params = {"diffuse": (0.5, 0.4, 0.3), "specular": (0.0, 0.0, 0.0), "roughness": 0.5}
    errors = F.fit_errors(m, "ggx", params)
    model = MODELS["ggx"]
    # samples 0..2 are inside the 80 degree cut-off; 3 is grazing (85 deg); 4 is unmeasured
    l2, lg = [], []
    for c in range(3):
        num_l2 = num_log = den = 0.0
        for k in (0, 1, 2):
            if not valid[k][c]:
                continue
            ci, co = wi[k][2], wo[k][2]
            rf = float(model.evaluate(params, np.array(wi[k]), np.array(wo[k]))[c])
            rm = rho[k][c]
            num_l2 += weights[k] * ci * co * (rf - rm) ** 2
            num_log += weights[k] * (math.log(1 + ci * rf) - math.log(1 + ci * rm)) ** 2
            den += weights[k]
        l2.append(num_l2 / den)
        lg.append(num_log / den)
    assert errors["l2"] == pytest.approx(math.sqrt(sum(l2) / 3), rel=1e-12)
    assert errors["log"] == pytest.approx(math.sqrt(sum(lg) / 3), rel=1e-12)
    assert set(errors) == set(F.METRICS)


def test_pure_lambert_metric_by_hand():
    """One sample, Lambert-only GGX at normal incidence: F0 = 0, cos_d = 1 -> rho = d / pi."""
    wi = [[0.0, 0.0, 1.0]]
    wo = [[0.0, 0.0, 1.0]]
    m = TableBrdf.from_rho(wi, wo, [[0.1, 0.2, 0.3]], [2.0], [[1, 1, 1]])
    p = {"diffuse": (0.6, 0.6, 0.6), "specular": (0.0, 0.0, 0.0), "roughness": 1.0}
    # roughness 1: alpha = 1, D = 1/pi, G1 = 1, spec = D / 4 times F = 0 at cos_d = 1
    rf = 0.6 / math.pi
    want_l2 = math.sqrt(sum((rf - r) ** 2 for r in (0.1, 0.2, 0.3)) / 3)
    want_log = math.sqrt(sum((math.log1p(rf) - math.log1p(r)) ** 2 for r in (0.1, 0.2, 0.3)) / 3)
    e = F.fit_errors(m, "ggx", p)
    assert e["l2"] == pytest.approx(want_l2, rel=1e-12)
    assert e["log"] == pytest.approx(want_log, rel=1e-12)


def test_cutoff_changes_the_samples(tiny):
    m = tiny[0]
    p = {"diffuse": (0.5, 0.4, 0.3), "specular": (0.0, 0.0, 0.0), "roughness": 0.5}
    assert F.fit_errors(m, "ggx", p, cutoff_deg=89.0) != F.fit_errors(m, "ggx", p)
    with pytest.raises(ParameterValueError, match="cutoff"):
        F.fit_errors(m, "ggx", p, cutoff_deg=0.0)
    with pytest.raises(ParameterValueError, match="no measured samples"):
        F.fit_errors(m, "ggx", p, cutoff_deg=5.0)


def test_bad_metric_and_model(tiny):
    m = tiny[0]
    with pytest.raises(ParameterValueError, match=r"'log'.*'l2'"):
        F.fit(m, "ggx", "l1")
    with pytest.raises(UnknownModelError, match="ggx"):
        F.fit(m, "phong", "log")
    assert issubclass(ParameterValueError, brdf_usd.BrdfUsdError)


def test_fit_dict_round_trip(tiny):
    fit = F.fit(tiny[0], "ggx", "l2")
    d = json.loads(json.dumps(fit.to_dict()))
    assert set(d) == {"model", "metric", "params", "errors", "samples", "seconds",
                      "measured_sha256"}
    back = F.Fit.from_dict(d)
    assert back == fit
    with pytest.raises(ParameterValueError):
        F.Fit.from_dict({**d, "metric": "nope"})
    with pytest.raises(ParameterValueError, match="params"):
        F.Fit.from_dict({"model": "ggx", "metric": "log"})
    with pytest.raises(UnknownModelError):
        F.Fit.from_dict({**d, "model": "phong"})
    assert tuple(fit.errors) == F.METRICS


def test_package_attribute_is_callable_after_submodule_import(tiny):
    """``import brdf_usd.fit`` sets the package attribute to the module; it still fits."""
    fit = brdf_usd.fit(tiny[0], "ggx", "l2")
    assert isinstance(fit, F.Fit)


# -- kernels ------------------------------------------------------------------------------


def _random_data(n=3000, seed=3):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(2, n, 3))
    v[..., 2] = np.abs(v[..., 2]) + 0.05
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    wi, wo = v
    m = TableBrdf.from_rho(wi, wo, np.full((n, 3), 0.1), np.ones(n), np.ones((n, 3)))
    return FP._prepare(m, 90.0)


@pytest.mark.parametrize("name", list(TRUTH))
def test_kernels_match_model_basis_and_finite_differences(name):
    d = _random_data()
    model = MODELS[name]
    p = model.check(TRUTH[name])
    b, o = model.linear_basis(p, *d.directions)
    prob = FP._Problem(model)
    u = prob.u_of(p)
    kb, ko, kdb, kdo = prob.basis_derivatives(u, d)
    np.testing.assert_allclose(kb, b, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(ko, np.broadcast_to(o[:, None] if o.ndim == 1 else o, ko.shape),
                               rtol=1e-10, atol=1e-14)
    prob.kernel = None  # the documented fallback: central differences of Model.linear_basis
    _, _, fdb, fdo = prob.basis_derivatives(u, d)
    scale = max(np.abs(fdb).max(), 1e-30)
    np.testing.assert_allclose(kdb, fdb, atol=1e-6 * scale)
    np.testing.assert_allclose(kdo, fdo, atol=1e-6 * max(np.abs(fdo).max(), 1e-30) + 1e-300)


def test_parameters_at_a_zero_bound_are_positive_zero():
    """A channel solved to -0 (real RGL paints: diffuse at its 0 bound) reports 0, not -0."""
    prob = FP._Problem(MODELS["ggx"])
    u = prob.u_of(MODELS["ggx"].check(TRUTH["ggx"]))
    x = np.array([[-0.0, 0.2, -0.0], [0.5, -0.0, 0.3]])
    p = prob.params(x, u)
    signs = [math.copysign(1.0, v) for name in ("diffuse", "specular") for v in p[name]]
    assert signs == [1.0] * 6, p
    assert "-0" not in json.dumps(p)


def test_box_lsq_matches_brute_force():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 40, 2))
    y = rng.normal(size=(3, 40))
    G = np.einsum("cnk,cnl->ckl", A, A)
    b = np.einsum("cnk,cn->ck", A, y)
    lo, hi = np.zeros((3, 2)), np.full((3, 2), 0.5)
    x = FP._box_lsq(G, b, lo, hi)
    grid = np.linspace(0, 0.5, 201)
    X0, X1 = np.meshgrid(grid, grid, indexing="ij")
    for c in range(3):
        r = A[c, :, 0, None, None] * X0 + A[c, :, 1, None, None] * X1 - y[c, :, None, None]
        f = np.sum(r * r, axis=0)
        i = np.unravel_index(np.argmin(f), f.shape)
        fx = np.sum((A[c] @ x[c] - y[c]) ** 2)
        assert fx <= f[i] + 1e-9
        assert np.all((x[c] >= 0) & (x[c] <= 0.5))


# -- synthetic MERL tables of known parameters --------------------------------------------


@pytest.fixture(scope="module")
def directions():
    return bin_directions()  # ~1 s, shared by the whole session


@pytest.fixture(scope="module")
def table(directions):
    """Factory of synthetic MERL tables of the TRUTH parameters, built once per module."""
    cache = {}

    def get(name, noise=0.0, seed=0):
        key = (name, noise, seed)
        if key not in cache:
            cache[key] = _table(name, directions, noise, seed)
        return cache[key]

    return get


def _table(name, directions, noise=0.0, seed=0):
    wi, wo = directions
    rho = MODELS[name].evaluate(TRUTH[name], wi, wo)
    rng = np.random.default_rng(seed)
    if noise:
        rho = rho * (1.0 + noise * rng.standard_normal(rho.shape))
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    valid &= rng.random(N_BINS) > 0.02  # a few unmeasured bins
    return MerlBrdf.from_values(rho, valid)


def _close(params, truth, rtol):
    for k, v in truth.items():
        np.testing.assert_allclose(params[k], v, rtol=rtol, atol=rtol * 0.01, err_msg=k)


@pytest.mark.parametrize("name", list(TRUTH))
@pytest.mark.parametrize("metric", F.METRICS)
def test_recovers_known_parameters_noise_free(name, metric, table):
    m = table(name)
    fit = F.fit(m, name, metric)
    _close(fit.params, TRUTH[name], 1e-3)
    assert fit.errors[metric] < 1e-5
    assert 0 < fit.samples < 0.1 * N_BINS  # the solver subsampled
    # the reported errors are the reference metric on every sample inside the cut-off
    ref = F.fit_errors(m, name, fit.params)
    for k in F.METRICS:
        assert fit.errors[k] == pytest.approx(ref[k], rel=1e-7, abs=1e-12)


@pytest.mark.parametrize("name", list(TRUTH))
def test_recovers_known_parameters_with_noise(name, table):
    m = table(name, 0.02, 1)
    fit = F.fit(m, name, "log")
    tol = {"ggx": 0.02, "ashikhmin_shirley": 0.03, "abc": 0.1}[name]
    _close({k: v for k, v in fit.params.items() if k != "diffuse" or name != "abc"},
           {k: v for k, v in TRUTH[name].items() if k != "diffuse" or name != "abc"}, tol)
    truth_err = F.fit_errors(m, name, TRUTH[name])["log"]
    assert fit.errors["log"] <= truth_err * 1.001  # at least as good as the truth on noisy data


def test_subsample_keeps_the_peak_and_is_unbiased(table):
    m = table("ggx")
    full = FP._prepare(m, 80.0)
    theta_h = np.arccos(full.ch)
    peak = theta_h < np.radians(F.PEAK_DEG)
    assert peak.sum() > 1000
    sub = FS._subsample(full, np.random.default_rng(0), 16_000)
    assert len(sub) < len(full) / 10
    assert np.sum(np.arccos(sub.ch) < np.radians(F.PEAK_DEG)) == peak.sum()
    # Horvitz-Thompson: subsampled weighted sums estimate the full ones
    params = {"diffuse": (0.3, 0.3, 0.3), "specular": (0.5, 0.5, 0.5), "roughness": 0.5}
    full_e = FM._errors(MODELS["ggx"].evaluate(params, *full.directions), full)
    est = [FM._errors(MODELS["ggx"].evaluate(params, *s.directions), s)
           for s in (FS._subsample(full, np.random.default_rng(i), 16_000) for i in range(4))]
    for k in F.METRICS:
        assert np.mean([e[k] for e in est]) == pytest.approx(full_e[k], rel=0.05)
    np.testing.assert_allclose(sub.w.sum(axis=0), full.w.sum(axis=0), rtol=0.05)


def test_model_without_kernel_uses_the_generic_path(table):
    ggx = MODELS["ggx"]
    plain = Model("ggx_plain", ggx.parameters, ggx.rho, ggx.basis, ggx.to_linear,
                  ggx.from_linear)
    m = table("ggx")
    fit = FV._run(m, plain, "log", 80.0, 0, n_starts=8, polish=1, max_nfev=20)
    _close(fit.params, TRUTH["ggx"], 1e-3)
