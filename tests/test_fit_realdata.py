"""Fits of real measurements: the 14 RGL materials and MERL materials rebuilt from neural fits.

Skips with a reason when ../shared/data is absent. The fast fit is also checked against a
thorough search (every sample, many starts, long refinement): it must land within 3% of it.
"""

from __future__ import annotations

import importlib
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import brdf_usd
from brdf_usd.models import MODELS
from brdf_usd.physics import DENSE_THETA_I, hemispherical_albedo, model_albedo

F = importlib.import_module("brdf_usd.fit")
FV = importlib.import_module("brdf_usd.fit.solver")

pytestmark = [pytest.mark.realdata, pytest.mark.slow]

MERL_NAMES = (
    "gold-metallic-paint", "blue-metallic-paint", "red-plastic", "alum-bronze", "chrome",
    "specular-black-phenolic", "violet-acrylic", "white-diffuse-bball", "pearl-paint", "nickel",
)
#: Upper bounds on the log error of a log fit (the worst seen: GGX 0.048, AS 0.059, ABC 0.044).
GGX_LOG_BOUND = 0.06
LOG_BOUND = {"ggx": GGX_LOG_BOUND, "ashikhmin_shirley": 0.07, "abc": 0.06}


def _rgl_files(rgl_dir):
    files = sorted(rgl_dir.glob("*.bsdf"))
    assert len(files) == 14
    return files


def _sensible(fit, model):
    m = MODELS[model]
    assert all(math.isfinite(v) and v >= 0 for v in fit.errors.values()), fit.errors
    checked = m.check(fit.params)  # within bounds, complete
    assert checked == fit.params
    assert 0 < fit.samples
    # the fit explains the data better than the model's defaults
    return checked


@pytest.fixture(scope="module")
def rgl_tables(rgl_dir):
    return {p.name.removesuffix("_rgb.bsdf"): brdf_usd.load(p) for p in _rgl_files(rgl_dir)}


@pytest.mark.parametrize("model", list(LOG_BOUND))
def test_rgl_all_materials(rgl_tables, model):
    for name, m in rgl_tables.items():
        fit = F.fit(m, model, "log")
        _sensible(fit, model)
        assert fit.errors["log"] < LOG_BOUND[model], (name, fit.errors)
        default = F.fit_errors(m, model, {})["log"]
        assert fit.errors["log"] < default, name


@pytest.fixture(scope="module")
def merl_tables(merl_from_nbrdf):
    return {n: brdf_usd.load(merl_from_nbrdf(n)) for n in MERL_NAMES}


@pytest.fixture(scope="module")
def merl_fit(merl_tables):
    """Fits of the MERL tables, each made once per module."""
    cache = {}

    def get(name, model="ggx", metric="log"):
        key = (name, model, metric)
        if key not in cache:
            cache[key] = F.fit(merl_tables[name], model, metric)
        return cache[key]

    return get


def test_merl_ggx_all_materials(merl_tables, merl_fit):
    for name in merl_tables:
        fit = merl_fit(name)
        _sensible(fit, "ggx")
        assert fit.errors["log"] < GGX_LOG_BOUND, (name, fit.errors)
        assert fit.seconds < 30


def test_merl_sensible_parameters(merl_fit):
    """What a user expects of these materials, from the GGX log fit."""
    p = {n: merl_fit(n).params for n in
         ("chrome", "white-diffuse-bball", "red-plastic", "gold-metallic-paint")}
    assert p["chrome"]["roughness"] < 0.15  # a mirror-like metal
    assert p["white-diffuse-bball"]["roughness"] > 0.3
    assert min(p["white-diffuse-bball"]["diffuse"]) > 0.1  # white, mostly diffuse
    r, g, b = p["red-plastic"]["diffuse"]
    assert r > 3 * g and r > 3 * b  # red
    r, g, b = p["gold-metallic-paint"]["specular"]
    assert r > g > b  # gold-coloured specular


@pytest.mark.parametrize("model", ["ashikhmin_shirley", "abc"])
def test_merl_other_models(merl_fit, model):
    for name in ("gold-metallic-paint", "red-plastic", "nickel"):
        fit = merl_fit(name, model)
        _sensible(fit, model)
        assert fit.errors["log"] < LOG_BOUND[model], (name, fit.errors)
    l2 = merl_fit("red-plastic", model, "l2")
    _sensible(l2, model)
    # each fit is best under its own metric, but the log fit spends up to 8% of its log error
    # on matching the measurement's energy (brdf_usd.fit.energy), which the l2 fit may not
    assert l2.errors["l2"] <= merl_fit("red-plastic", model).errors["l2"] * 1.001
    assert l2.errors["log"] >= merl_fit("red-plastic", model).errors["log"] / 1.08


def test_abc_beats_ggx_on_merl(merl_fit):
    """Löw et al.'s finding: ABC fits MERL materials better than the classic microfacet lobe."""
    for name in ("gold-metallic-paint", "nickel"):
        assert merl_fit(name, "abc").errors["log"] < merl_fit(name).errors["log"], name


# -- the fast fit against a thorough search -----------------------------------------------


@pytest.mark.parametrize("model", list(LOG_BOUND))
@pytest.mark.parametrize("name", ["chm_mint", "ilm_solo_m_68"])
def test_fast_fit_near_thorough_optimum_rgl(rgl_tables, name, model):
    m = rgl_tables[name]
    fast = F.fit(m, model, "log")
    slow = F.thorough_fit(m, model, "log", seed=1, n_starts=16)
    assert slow.samples >= fast.samples
    assert fast.errors["log"] <= 1.03 * slow.errors["log"], (fast.errors, slow.errors)


@pytest.mark.parametrize("metric", F.METRICS)
def test_fast_fit_near_thorough_optimum_merl(merl_tables, merl_fit, metric):
    """GGX on a full MERL table against a search with 3x the samples, a 48-point grid and the
    refinement of every local minimum of the grid on all of those samples."""
    m = merl_tables["gold-metallic-paint"]
    fast = merl_fit("gold-metallic-paint", "ggx", metric)
    slow = FV._run(m, "ggx", metric, 80.0, 1, target=80_000, n_starts=48, polish=20,
                  max_nfev=200, coarse=0)
    assert slow.samples > 2 * fast.samples
    assert fast.errors[metric] <= 1.03 * slow.errors[metric], (fast.errors, slow.errors)
    np.testing.assert_allclose(fast.params["roughness"], slow.params["roughness"], rtol=0.05)


# -- plausible, energy-matching fits (issue 16) ---------------------------------------------

#: MERL materials whose fits were implausible or far from their energy before the energy
#: constraints, beside MERL_NAMES; BRDF_USD_ALL_MERL=1 checks all 100.
PLAUSIBLE_MERL = (*MERL_NAMES, "alumina-oxide", "yellow-phenolic", "specular-white-phenolic",
                  "black-obsidian", "two-layer-gold")


def _merl_names(nbrdf_tool):
    if not os.environ.get("BRDF_USD_ALL_MERL"):
        return PLAUSIBLE_MERL
    out = subprocess.run([sys.executable, str(nbrdf_tool), "--list"], check=True,
                         capture_output=True, text=True).stdout
    return tuple(out.split())


@pytest.mark.parametrize("model", list(LOG_BOUND))
def test_every_fit_is_plausible_at_every_angle(rgl_tables, merl_from_nbrdf, nbrdf_tool, model):
    """Model albedo <= 1 on 0..85 degrees by 1 (DENSE_THETA_I) for the fit of every RGL file
    and of the MERL subset (all 100 with BRDF_USD_ALL_MERL=1; tables rebuilt once a session)."""
    worst = {}
    for name, m in rgl_tables.items():
        worst[name] = model_albedo(model, F.fit(m, model).params, DENSE_THETA_I).max()
    for name in _merl_names(nbrdf_tool):
        m = brdf_usd.load(merl_from_nbrdf(name))
        worst[name] = model_albedo(model, F.fit(m, model).params, DENSE_THETA_I).max()
    bad = {k: round(float(v), 4) for k, v in worst.items() if not v <= 1.0 + 1e-9}
    assert not bad, bad


#: Today's (before issue 16) GGX log errors, from the unconstrained fit on main.
UNCONSTRAINED_LOG = {"chm_orange": 0.03686, "ilm_solo_m_68": 0.02387}


def test_issue_16_cases(rgl_tables):
    """chm_orange's GGX fit had F0 red at its bound 1 plus diffuse (max albedo 1.04 for a
    measurement of 0.97): now plausible, within 5% of the measurement's energy, and within 10%
    of the unconstrained error. ilm_solo_m_68's fit reflects twice the measurement's energy in
    red and green: Schlick's grazing Fresnel gives any smooth GGX lobe more energy than this
    measurement has there (the band is out of reach), so those channels keep the fit's own
    energy (no brighter than before, 2.1x); blue is matched."""
    for name, ratio_bound in (("chm_orange", (0.05, 0.05, 0.05)),
                              ("ilm_solo_m_68", (1.1, 1.1, 0.05))):
        m = rgl_tables[name]
        fit = F.fit(m, "ggx")
        assert model_albedo("ggx", fit.params, DENSE_THETA_I).max() <= 1.0 + 1e-9
        assert fit.errors["log"] <= 1.1 * UNCONSTRAINED_LOG[name], fit.errors
        ratio = hemispherical_albedo("ggx", fit.params) / hemispherical_albedo(m)
        assert np.all(np.abs(ratio - 1.0) <= np.add(ratio_bound, 1e-6)), (name, ratio)
