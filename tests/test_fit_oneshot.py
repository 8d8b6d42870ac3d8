"""The fit in a one-shot process: numpy and the package's own solver only (no numba, no
scipy.optimize), with the results of the numba/SciPy code it replaced (issue 19)."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import numpy as np
import pytest

import brdf_usd
from brdf_usd.measured.synthetic import synthetic_merl
from brdf_usd.models import MODELS

from .fakes import TableBrdf

FK = importlib.import_module("brdf_usd.fit._kernels")
FM = importlib.import_module("brdf_usd.fit.metrics")
FP = importlib.import_module("brdf_usd.fit.problem")
FE = importlib.import_module("brdf_usd.fit.energy")
FV = importlib.import_module("brdf_usd.fit.solver")
TRF = importlib.import_module("brdf_usd.fit._trf")

#: ``brdf_usd.fit(synthetic_merl(seed=0, preset="gold")[0], model, metric)`` as the numba
#: kernels and ``scipy.optimize.least_squares`` computed it (commit 5a09f5d).
BEFORE = {
    ("ggx", "log"): ({"diffuse": [0.0, 0.0, 0.0],
                      "specular": [0.9499236861016003, 0.639972792384902, 0.27000320632098984],
                      "roughness": 0.28002193629496797},
                     {"log": 0.0012456291181741671, "l2": 0.008853192410520013}),
    ("ggx", "l2"): ({"diffuse": [0.0, 0.0, 0.0],
                     "specular": [0.950012096101857, 0.6400278305272863, 0.27004661032538024],
                     "roughness": 0.28001736788074255},
                    {"log": 0.0012455797141817369, "l2": 0.008850476687359637}),
    ("ashikhmin_shirley", "log"): (
        {"diffuse": [0.8715561031494498, 0.2220345550836807, 0.05090222313077546],
         "specular": [0.8415172779483572, 0.5636939911120066, 0.24048338520614984],
         "exponent": 204.62436269823348},
        {"log": 0.041921155597968086, "l2": 0.25666101109919737}),
    ("abc", "log"): ({"diffuse": [0.0, 0.0, 0.0],
                      "A": [71.88652999528315, 50.46820781985431, 22.899149009573886],
                      "B": 694.0771191239567, "C": 1.583470316642161,
                      "ior": 14.236214475290037},
                     {"log": 0.019469798370636275, "l2": 0.1596526280140051}),
}


@pytest.fixture(scope="module")
def gold():
    return synthetic_merl(seed=0, preset="gold")[0]


@pytest.mark.parametrize("key", list(BEFORE))
def test_the_fit_equals_the_numba_and_scipy_fit(gold, key):
    params, errors = BEFORE[key]
    f = brdf_usd.fit(gold, *key)
    for name, value in params.items():
        np.testing.assert_allclose(f.params[name], value, rtol=1e-9, atol=1e-12, err_msg=name)
    for metric, value in errors.items():
        assert f.errors[metric] == pytest.approx(value, rel=1e-10), metric


def test_prepare_is_the_definition(gold):
    # every sample inside the cut-off with a positive weight and a measured channel; rho = c / s
    # clamped at 0 where measured, 0 elsewhere; the geometry from the directions
    wi, wo = gold.directions
    cut = np.cos(np.radians(70.0))
    idx, geo, y, w = FK.prepare(wi, wo, gold.weights, gold.valid, gold.coefficients,
                                gold.factors, cut)
    keep = ((wi[:, 2] >= cut) & (wo[:, 2] >= cut) & (gold.weights > 0)
            & gold.valid.any(axis=1))
    np.testing.assert_array_equal(idx, np.flatnonzero(keep))
    cd = np.sqrt(np.maximum(0.5 * (1.0 + np.sum(wi[idx] * wo[idx], axis=1)), 1e-300))
    np.testing.assert_array_equal(geo[0], wi[idx, 2])
    np.testing.assert_array_equal(geo[3], np.minimum(cd, 1.0))
    np.testing.assert_allclose(geo[2], np.clip((wi[idx, 2] + wo[idx, 2]) / (2 * cd), -1, 1),
                               rtol=1e-15)
    rho = gold.coefficients[idx] / np.broadcast_to(gold.factors, (len(gold), 3))[idx]
    valid = gold.valid[idx]
    np.testing.assert_array_equal(y, np.where(valid, np.maximum(rho, 0.0), 0.0))
    np.testing.assert_array_equal(w, np.where(valid, gold.weights[idx][:, None], 0.0))
    # the sampling's geometry is computed once and shared by every table of it
    assert FK._sampling(wi, wo, gold.weights, cut)[1] is FK._sampling(wi, wo, gold.weights, cut)[1]


def test_prepare_of_a_small_table_with_holes_and_per_sample_factors():
    rng = np.random.default_rng(1)
    n = 500
    v = rng.normal(size=(2, n, 3))
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    wi, wo = v
    valid = rng.random((n, 3)) > 0.2
    m = TableBrdf.from_rho(wi, wo, rng.uniform(-0.1, 2.0, (n, 3)), rng.uniform(0, 1, n),
                           valid)
    d = FP._prepare(m, 85.0)
    inside = (wi[:, 2] >= np.cos(np.radians(85.0))) & (wo[:, 2] >= np.cos(np.radians(85.0)))
    keep = inside & (wi[:, 2] > 0) & (wo[:, 2] > 0) & (m.weights > 0) & valid.any(axis=1)
    assert len(d) == keep.sum()
    samples = np.where(m.valid, m.coefficients / m.factors, 0.0)[keep]
    np.testing.assert_allclose(d.y, np.maximum(samples, 0.0), rtol=1e-15)


def test_error_sums_are_the_metrics(gold):
    d = FP._prepare(gold, 80.0)
    prob = FP._Problem(MODELS["ggx"])
    params = prob.model.check({"diffuse": 0.02, "specular": (0.9, 0.6, 0.3),
                               "roughness": 0.25})
    fused = FM._errors_fused(prob, params, d)
    plain = FM._errors(MODELS["ggx"].evaluate(params, *d.directions), d)
    for metric in ("log", "l2"):
        assert fused[metric] == pytest.approx(plain[metric], rel=1e-11)


@pytest.mark.parametrize("name", ["ggx", "ashikhmin_shirley", "abc"])
def test_the_dense_check_equals_the_model_albedo(name):
    from brdf_usd.physics import DENSE_THETA_I, model_albedo

    params = {"ggx": {"diffuse": 0.1, "specular": (0.9, 0.5, 0.2), "roughness": 0.05},
              "ashikhmin_shirley": {"diffuse": 0.3, "specular": 0.2, "exponent": 3000.0},
              "abc": {"diffuse": 0.05, "A": 2.0, "B": 300.0, "C": 1.2, "ior": 1.6}}[name]
    prob = FP._Problem(MODELS[name])
    p = prob.model.check(params)
    u = prob.u_of(p)
    alpha, alpha_o = FE._dense_rows().albedo_basis(prob, u)
    x = np.asarray(prob.model.to_linear(p), float)
    # (the models' kernels are compiled with fastmath: the same to 1e-9)
    np.testing.assert_allclose(alpha @ x + alpha_o, model_albedo(prob.model, p, DENSE_THETA_I),
                               rtol=2e-9, atol=1e-15)


@pytest.mark.parametrize(("model", "metric"), [("ggx", "log"), ("abc", "l2"),
                                               ("ashikhmin_shirley", "log")])
def test_the_solver_takes_scipys_steps(gold, model, metric):
    # the refinement's own problems (bounds, penalties of the energy budget), from a start away
    # from the optimum: the vendored TRF against scipy.optimize.least_squares
    from scipy.optimize import least_squares

    prob = FP._Problem(MODELS[model])
    d = FV._subsample(FP._prepare(gold, 80.0), np.random.default_rng(0), 3000, False)
    budget = FE.Budget(gold, prob)
    u0 = 0.7 * prob.u_lo + 0.3 * prob.u_hi
    x0 = FV._Projection(prob, d, d.w).value(u0, metric)[1]
    fun, jac, z0, lo, hi = FV._objective(prob, d, metric, x0, u0, budget)
    for tol, nfev in ((1e-6, 20), (1e-10, 60)):
        z, r = TRF.least_squares(fun, z0, jac, lo, hi, max_nfev=nfev, ftol=tol, xtol=tol,
                                 gtol=tol)
        ref = least_squares(fun, z0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac",
                            tr_solver="exact", max_nfev=nfev, ftol=tol, xtol=tol, gtol=tol)
        np.testing.assert_allclose(z, ref.x, rtol=1e-9, atol=1e-12)
        assert float(r @ r) == pytest.approx(float(ref.fun @ ref.fun), rel=1e-9)


def test_the_solver_refuses_what_least_squares_refuses():
    def f(z):
        return z - 1.0

    def j(z):
        return np.eye(2)

    with pytest.raises(ValueError, match="outside of provided bounds"):
        TRF.least_squares(f, np.array([2.0, 0.0]), j, np.zeros(2), np.ones(2), max_nfev=5,
                          ftol=1e-8, xtol=1e-8, gtol=1e-8)
    with pytest.raises(ValueError, match="strictly less"):
        TRF.least_squares(f, np.zeros(2), j, np.ones(2), np.ones(2), max_nfev=5, ftol=1e-8,
                          xtol=1e-8, gtol=1e-8)
    z, _ = TRF.least_squares(f, np.array([0.2, 0.4]), j, np.zeros(2), np.full(2, 0.5),
                             max_nfev=50, ftol=1e-12, xtol=1e-12, gtol=1e-12)
    np.testing.assert_allclose(z, [0.5, 0.5], atol=1e-9)  # the bound, from inside


def test_a_fit_loads_neither_numba_nor_scipy(tmp_path):
    path = synthetic_merl(seed=2, preset="gold")[0].save(tmp_path / "gold.binary")
    code = ("import sys, json\nfrom brdf_usd.cli import run\n"
            f"sys.argv = ['usdbrdf', 'fit', {str(path)!r}, '--json']\n"
            "try:\n    run()\nexcept SystemExit:\n    pass\n"
            "print(json.dumps(sorted(m for m in ('numba', 'scipy', 'pxr') if m in sys.modules)))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []
    assert json.loads("\n".join(r.stdout.strip().splitlines()[:-1]))["model"] == "ggx"
