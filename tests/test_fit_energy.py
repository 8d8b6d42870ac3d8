"""Plausible, energy-matching fits: the constrained colour solve against brute force, known
plausible parameters recovered with their energy, implausible measurements fitted plausibly."""

from __future__ import annotations

import importlib
import logging
import subprocess
import sys

import numpy as np
import pytest

from brdf_usd.measured.synthetic import synthetic_merl
from brdf_usd.models import MODELS
from brdf_usd.physics import DENSE_THETA_I, hemispherical_albedo, model_albedo

F = importlib.import_module("brdf_usd.fit")
FE = importlib.import_module("brdf_usd.fit.energy")
FV = importlib.import_module("brdf_usd.fit.solver")

EXACT = {"coat": 0.0, "retro": False, "noise": 0.0, "holes": 0.0}
#: A GGX + Lambert material that reflects more than it receives: diffuse 0.3 plus F0 0.9
#: (directional albedo ~1.2 at normal incidence).
OVERBRIGHT = {"diffuse": (0.3, 0.3, 0.3), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}


def _ggx(truth):
    return {k: truth[k] for k in ("diffuse", "specular", "roughness")}


@pytest.fixture(scope="module")
def overbright(tmp_path_factory):
    table, truth = synthetic_merl(**OVERBRIGHT, **EXACT)
    return table, _ggx(truth), table.save(tmp_path_factory.mktemp("energy") / "over.binary")


def test_constrained_lsq_matches_brute_force():
    rng = np.random.default_rng(0)
    B = rng.normal(size=(3, 40, 2))
    y = rng.normal(size=(3, 40)) + 1.0
    G = np.einsum("cnk,cnl->ckl", B, B)
    b = np.einsum("cnk,cn->ck", B, y)
    # the box [0, 0.5]^2 and two half-planes that cut it
    A = np.array([[1, 0], [0, 1], [-1, 0], [0, -1], [1, 1], [0.3, -1.0]], float)
    c = np.array([0.5, 0.5, 0.0, 0.0, 0.6, 0.1])
    x = FE.constrained_lsq(G, b, np.broadcast_to(A, (3, *A.shape)), np.broadcast_to(c, (3, 6)), 4)
    grid = np.linspace(0, 0.5, 401)
    X = np.stack(np.meshgrid(grid, grid, indexing="ij"), axis=-1).reshape(-1, 2)
    X = X[np.all(X @ A.T <= c + 1e-12, axis=1)]
    for ch in range(3):
        f = np.sum((X @ B[ch].T - y[ch]) ** 2, axis=1)
        fx = np.sum((B[ch] @ x[ch] - y[ch]) ** 2)
        assert np.all(A @ x[ch] <= c + 1e-9)
        assert fx <= f.min() + 1e-9


def test_constrained_lsq_says_when_nothing_is_feasible():
    G = np.broadcast_to(np.eye(2), (3, 2, 2))
    b = np.ones((3, 2))
    A = np.broadcast_to(np.array([[1.0, 0.0], [-1.0, 0.0]]), (3, 2, 2)).copy()
    c = np.array([[1.0, -2.0], [1.0, 0.0], [1.0, 0.0]])  # channel 0: x0 <= 1 and x0 >= 2
    x = FE.constrained_lsq(G, b, A, c)
    assert np.isnan(x[0]).all()
    np.testing.assert_allclose(x[1:], 1.0)


def test_plausible_truth_is_recovered_with_its_energy():
    table, truth = synthetic_merl(preset="gold", **EXACT)
    fit = F.fit(table, "ggx")
    for k, v in _ggx(truth).items():
        np.testing.assert_allclose(fit.params[k], v, rtol=2e-3, atol=2e-4, err_msg=k)
    assert model_albedo("ggx", fit.params, DENSE_THETA_I).max() <= 1.0
    ratio = hemispherical_albedo("ggx", fit.params) / hemispherical_albedo(table)
    np.testing.assert_allclose(ratio, 1.0, atol=0.01)


@pytest.mark.parametrize("model", list(MODELS))
def test_overbright_measurement_is_fitted_plausibly_and_says_so(overbright, model, caplog):
    table, truth, _ = overbright
    assert model_albedo("ggx", truth, DENSE_THETA_I).max() > 1.15
    with caplog.at_level(logging.WARNING, logger="brdf_usd"):
        fit = F.fit(table, model)
    warnings = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1, [r.getMessage() for r in warnings]
    assert "reflects more light than it receives" in warnings[0].getMessage()
    a = model_albedo(model, fit.params, DENSE_THETA_I)
    assert a.max() <= 1.0 + 1e-9
    # pressed against the bound, not darkened beyond need (Ashikhmin-Shirley at Rd = 1 reaches
    # only 0.976: its diffuse term is weighted by 1 - Rs)
    assert a.max() > 0.97
    if model == "ggx":
        # the closest plausible model: better than the truth's colours scaled down into
        # plausibility (the largest scale, by bisection)
        def scaled(k):
            return {**truth, "diffuse": tuple(k * v for v in truth["diffuse"]),
                    "specular": tuple(k * v for v in truth["specular"])}

        lo, hi = 0.0, 1.0
        for _ in range(30):
            k = 0.5 * (lo + hi)
            plausible = model_albedo("ggx", scaled(k), DENSE_THETA_I).max() <= 1.0
            lo, hi = (k, hi) if plausible else (lo, k)
        assert fit.errors["log"] < F.fit_errors(table, "ggx", scaled(lo))["log"]


def test_overbright_l2_fit_is_plausible(overbright):
    fit = F.fit(overbright[0], "ggx", "l2")
    assert model_albedo("ggx", fit.params, DENSE_THETA_I).max() <= 1.0 + 1e-9


def test_cli_says_so_in_one_stderr_line_and_fits(overbright):
    cli = "import sys; from brdf_usd.cli import main; sys.exit(main(sys.argv[1:]))"
    r = subprocess.run([sys.executable, "-c", cli, "fit", str(overbright[2])],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "reflects more light than it receives" in lines[0], r.stderr
    assert "over.binary" in lines[0] and "ggx" in lines[0]
    assert "ggx fit (log metric)" in r.stdout


def test_energy_error_zero_keeps_the_plausible_fit_only():
    """With no error allowed for the energy, the fit is the plausible optimum of the metric."""
    table, _ = synthetic_merl(preset="red_plastic", seed=2)
    free = FV._run(table, "ggx", "log", 80.0, 0, energy_error=0.0)
    matched = F.fit(table, "ggx")
    h = hemispherical_albedo(table)
    off = lambda f: np.abs(hemispherical_albedo("ggx", f.params) / h - 1).max()  # noqa: E731
    assert off(matched) <= max(off(free), FE.ENERGY_TOLERANCE + 1e-6)
    assert matched.errors["log"] <= (1.0 + FE.ENERGY_ERROR) * free.errors["log"] * 1.001
    assert free.errors["log"] <= matched.errors["log"] * 1.001
