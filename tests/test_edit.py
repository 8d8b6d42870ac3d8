"""The differential edit, the large-edit blend and edit deltas (brdf_usd.edit)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from brdf_usd.edit import (
    AUTO_BLEND_FULL,
    AUTO_BLEND_START,
    EditSession,
    apply_deltas,
    auto_blend,
    check_blend,
    edit,
    edit_deltas,
)
from brdf_usd.errors import ParameterValueError, UnknownParameterError
from brdf_usd.measured.coordinates import spherical_to_direction
from brdf_usd.measured.merl import N_BINS, MerlBrdf
from brdf_usd.models import MODELS
from brdf_usd.models.base import Model, Parameter

from .fakes import NORMAL, TableBrdf, ggx_at_normal, make_fit

GGX = MODELS["ggx"]


def random_pairs(n, seed=0):
    rng = np.random.default_rng(seed)
    wi = spherical_to_direction(np.arccos(rng.uniform(0.05, 1, n)), rng.uniform(0, 2 * np.pi, n))
    wo = spherical_to_direction(np.arccos(rng.uniform(0.05, 1, n)), rng.uniform(0, 2 * np.pi, n))
    return wi, wo


# -- hand-worked single coefficients ------------------------------------------------------------


def test_single_coefficient_edit_by_hand():
    fitp = {"diffuse": (0.2, 0.3, 0.4), "specular": (0.5, 0.5, 0.5), "roughness": 0.5}
    # roughness 0.5: rho = (d + 4 F0) / pi = (2.2, 2.3, 2.4) / pi; roughness 1: (d + F0/4) / pi
    assert np.allclose(ggx_at_normal(**fitp), np.array([2.2, 2.3, 2.4]) / math.pi)
    s = np.array([[2.0, 3.0, 4.0]])
    c = np.array([[1.6, 0.5, 3.0]])  # R and B above the fitted value, G below: G clamps
    m = TableBrdf(NORMAL, NORMAL, c, True, s)
    edited = {"roughness": 1.0, "specular": (0.5, 0.5, 0.9)}
    rho_e = np.array([0.2 + 0.125, 0.3 + 0.125, 0.4 + 0.225]) / math.pi
    rho_f = np.array([2.2, 2.3, 2.4]) / math.pi
    want = np.maximum(0.0, c + s * (rho_e - rho_f))
    assert want[0, 1] == 0.0 and want[0, 0] > 0 and want[0, 2] > 0
    for kernels in (True, False):
        out = EditSession(m, "ggx", fitp, kernels=kernels, transfer="additive").apply(edited)
        assert np.allclose(out.coefficients, want, rtol=1e-12, atol=1e-15)
    # Through the front function with a fit object, missing parameters keep the fit's values;
    # brdf_usd.edit is callable even though importing brdf_usd.edit (the module) rebinds it.
    import brdf_usd
    import brdf_usd.edit

    rho_e = np.array([0.325, 0.425, 0.525]) / math.pi
    for front in (edit, brdf_usd.edit):
        out = front(m, make_fit("ggx", fitp), {"roughness": 1.0}, transfer="additive")
        assert np.allclose(out.coefficients, np.maximum(0, c + s * (rho_e - rho_f)), rtol=1e-12)


def test_colour_only_edit_by_hand():
    fitp = {"diffuse": (0.2, 0.3, 0.4), "specular": (0.5, 0.5, 0.5), "roughness": 0.5}
    s = np.array([[2.0, 3.0, 4.0]])
    c = np.array([[1.6, 2.5, 3.0]])
    m = TableBrdf(NORMAL, NORMAL, c, True, s)
    # At the normal the diffuse basis is 1/pi and the specular one 1/(4 pi alpha^2) = 4/pi.
    ed = {"diffuse": (0.1, 0.3, 0.6), "specular": (0.6, 0.4, 0.5)}
    d_rho = (np.array([-0.1, 0.0, 0.2]) + 4 * np.array([0.1, -0.1, 0.0])) / math.pi
    for kernels in (True, False):
        out = EditSession(m, "ggx", fitp, kernels=kernels, transfer="additive").apply(ed)
        assert np.allclose(out.coefficients, np.maximum(0, c + s * d_rho), rtol=1e-12)


def test_edit_matches_independent_ggx_vectors(vectors):
    cases = [c for c in json.loads((vectors / "models.json").read_text())["cases"]
             if c["model"] == "ggx"]
    fit_case, edit_case = cases[0], cases[1]  # roughness 0.35 -> 0.08, diffuse -> 0
    wi, wo = np.array(fit_case["wi"]), np.array(fit_case["wo"])
    rho_f, rho_e = np.array(fit_case["rho"]), np.array(edit_case["rho"])
    rng = np.random.default_rng(3)
    n = len(wi)
    s = rng.uniform(0.5, 3.0, (n, 3))
    c = s * rho_f * rng.uniform(0.7, 1.3, (n, 3))  # "measured": the fit with detail
    valid = rng.uniform(size=(n, 3)) > 0.15
    m = TableBrdf(wi, wo, c, valid, s)
    want = np.where(valid, np.maximum(0.0, c + s * (rho_e - rho_f)), c)
    assert np.any(valid & (want == 0.0))  # the narrowing edit clamps some coefficients
    for kernels in (True, False):
        out = EditSession(m, "ggx", fit_case["params"], kernels=kernels,
                          transfer="additive").apply(edit_case["params"])
        assert np.allclose(out.coefficients, want, rtol=1e-6, atol=1e-9)


# -- invariants -------------------------------------------------------------------------------


def small_table(seed=0, negatives=False, model=GGX, params=None):
    wi, wo = random_pairs(400, seed)
    rng = np.random.default_rng(seed)
    truth = params or {"diffuse": (0.3, 0.2, 0.1), "specular": (0.6, 0.5, 0.4), "roughness": 0.3}
    s = rng.uniform(0.5, 2.0, (400, 1))
    c = s * model.evaluate(truth, wi, wo) * rng.uniform(0.8, 1.2, (400, 3))
    if negatives:
        c[:40] = -rng.uniform(0.001, 0.01, (40, 3))
    valid = rng.uniform(size=(400, 3)) > 0.1
    c = np.where(valid, c, 99.0)  # unmeasured entries hold something an edit must not touch
    return TableBrdf(wi, wo, c, valid, s, rng.uniform(0.1, 1.0, 400)), truth


@pytest.mark.parametrize("kernels", [True, False])
def test_unmeasured_coefficients_untouched(kernels):
    m, truth = small_table()
    for params, blend in (({"roughness": 0.1}, 0.0), ({"specular": (1, 0, 0)}, 0.5),
                          ({"roughness": 0.8}, 1.0), ({"roughness": 0.05}, "auto")):
        out = EditSession(m, "ggx", truth, kernels=kernels).coefficients(params, blend)
        assert np.array_equal(out[~m.valid], m.coefficients[~m.valid])


def test_identity_edit_is_bit_identical():
    m, truth = small_table(negatives=True)
    for params in ({}, dict(truth), {"roughness": truth["roughness"]}):
        assert edit(m, make_fit("ggx", truth), params).to_bytes() == m.to_bytes()
        assert EditSession(m, "ggx", truth).apply(params, "auto").to_bytes() == m.to_bytes()


def test_negative_source_coefficients_are_kept_not_zeroed():
    m, truth = small_table(negatives=True)
    neg = m.valid & (m.coefficients < 0)
    assert neg.sum() > 50
    ed = EditSession(m, "ggx", truth, transfer="additive")
    # A lowering edit: negatives stay where they were (clamped at min(0, c)), others >= 0.
    low = ed.coefficients({"diffuse": (0, 0, 0), "specular": (0, 0, 0)})
    assert np.array_equal(low[neg], m.coefficients[neg])
    assert np.all(low[m.valid & ~neg] >= 0.0)
    # A raising edit moves them by s * d_rho as any other coefficient.
    up = {"diffuse": (0.9, 0.9, 0.9)}
    d_rho = GGX.evaluate({**truth, **up}, *m.directions) - GGX.evaluate(truth, *m.directions)
    want = m.coefficients + np.broadcast_to(m.factors, m.coefficients.shape) * d_rho
    assert np.allclose(ed.coefficients(up)[neg], want[neg], rtol=1e-12)


@pytest.mark.parametrize("kernels", [True, False])
def test_blend_endpoints_and_midpoint(kernels):
    m, truth = small_table()
    fitp = {**truth, "roughness": 0.35}
    ed = EditSession(m, "ggx", fitp, kernels=kernels)
    p = {"roughness": 0.12, "specular": (0.8, 0.3, 0.2)}
    s = np.broadcast_to(m.factors, m.coefficients.shape)
    parametric = np.where(m.valid, s * GGX.evaluate({**fitp, **p}, *m.directions),
                          m.coefficients)
    one = ed.apply(p, 1.0).coefficients
    # the parametric table: the kernels' pass agrees with numpy to rounding, numpy's bit for bit
    if kernels:
        np.testing.assert_allclose(one, parametric, rtol=1e-12, atol=0.0)
    else:
        assert one.tobytes() == parametric.tobytes()
    assert np.array_equal(one[~m.valid], m.coefficients[~m.valid])
    d = ed.coefficients(p, 0.0)
    half = ed.coefficients(p, 0.25)
    assert np.allclose(half[m.valid], (0.75 * d + 0.25 * parametric)[m.valid], rtol=1e-12)


@pytest.mark.parametrize("name", list(MODELS))
def test_every_model_kernels_agree_with_numpy_and_formula(name):
    model = MODELS[name]
    fitp = model.defaults()
    m, _ = small_table(model=model, params=fitp)
    wi, wo = m.directions
    scalars = {p.name: p.check(min(p.bounds[1], p.default * 1.7)) for p in model.parameters
               if p.kind == "scalar"}
    colours = {p.name: p.check(np.clip(np.asarray(p.default) * (0.6, 1.1, 1.3), *p.bounds))
               for p in model.parameters if p.kind == "colour"}
    s = np.broadcast_to(m.factors, m.coefficients.shape)
    for p in (scalars, colours, {**scalars, **colours}):
        q = model.check(p, base=fitp)
        want = np.maximum(0.0, m.coefficients + s * (model.evaluate(q, wi, wo)
                                                     - model.evaluate(fitp, wi, wo)))
        want = np.where(m.valid, want, m.coefficients)
        fast = EditSession(m, model, fitp, transfer="additive").coefficients(p)
        slow = EditSession(m, model, fitp, kernels=False, transfer="additive").coefficients(p)
        assert np.allclose(fast, want, rtol=1e-10, atol=1e-12)
        assert np.allclose(slow, want, rtol=1e-10, atol=1e-12)


# -- the automatic blend ----------------------------------------------------------------------


def test_auto_blend_rule():
    assert auto_blend(0.0) == 0.0
    assert auto_blend(AUTO_BLEND_START) == 0.0
    assert auto_blend(AUTO_BLEND_FULL) == 1.0
    assert auto_blend(1.0) == 1.0
    mid = 0.5 * (AUTO_BLEND_START + AUTO_BLEND_FULL)
    assert auto_blend(mid) == pytest.approx(0.5)
    f = np.linspace(0, 1, 201)
    b = np.array([auto_blend(x) for x in f])
    assert np.all(np.diff(b) >= 0) and np.all((b >= 0) & (b <= 1))


@pytest.fixture(scope="module")
def merl_case():
    """A MERL table: GGX with measured-like detail (5% noise, structured), unmeasured bins
    below the horizon and in holes; the "fit" is slightly off, as any real fit is."""
    m0 = MerlBrdf(np.zeros((3, N_BINS)))
    wi, wo = m0.directions
    truth = {"diffuse": (0.1, 0.05, 0.03), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}
    rng = np.random.default_rng(7)
    rho = GGX.evaluate(truth, wi, wo) * (1 + 0.05 * rng.standard_normal((N_BINS, 3)))
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0) & (rng.uniform(size=N_BINS) > 0.02)
    m = MerlBrdf.from_values(np.clip(rho, 0, None), valid)
    fitp = {"diffuse": (0.1, 0.05, 0.03), "specular": (0.85, 0.6, 0.32), "roughness": 0.32}
    return m, fitp


def test_clamped_fraction_zero_positive_and_monotone(merl_case):
    m, fitp = merl_case
    ed = EditSession(m, "ggx", fitp, transfer="additive")
    assert ed.clamped_fraction({}) == 0.0
    # Raising every colour only adds energy: nothing is clamped.
    assert ed.clamped_fraction({"diffuse": (0.2, 0.1, 0.1), "specular": (1, 0.7, 0.4)}) == 0.0
    fractions = [ed.clamped_fraction({"roughness": r}) for r in (0.3, 0.2, 0.12, 0.06, 0.03)]
    assert fractions[-1] > AUTO_BLEND_START  # a strong narrowing edit blends
    assert np.all(np.diff(fractions) > 0)
    assert auto_blend(fractions[-1]) > 0.0
    # numpy reference of the documented rule
    p = GGX.check({"roughness": 0.06}, base=fitp)
    wi, wo = m.directions
    s = m.factors
    u = m.coefficients + s * (GGX.evaluate(p, wi, wo) - GGX.evaluate(fitp, wi, wo))
    W = (m.weights * wi[:, 2].clip(0) * wo[:, 2].clip(0))[:, None]
    removed = np.sum(np.where(m.valid, W * np.maximum(0, -u) / s, 0))
    energy = np.sum(np.where(m.valid, W * np.abs(m.coefficients) / s, 0))
    assert fractions[3] == pytest.approx(removed / energy, rel=1e-9)
    # "auto" is the fixed blend it picks.
    a = ed.apply({"roughness": 0.03}, "auto")
    b = ed.apply({"roughness": 0.03}, auto_blend(fractions[-1]))
    assert a.to_bytes() == b.to_bytes()


def test_merl_edit_identity_formula_and_parallel(merl_case):
    m, fitp = merl_case
    ed = EditSession(m, "ggx", fitp, transfer="additive")
    assert ed.apply({}).to_bytes() == m.to_bytes()
    assert ed.apply(dict(fitp)).to_bytes() == m.to_bytes()
    p = {"roughness": 0.2, "specular": (0.3, 0.6, 0.9)}
    out = ed.apply(p)
    assert isinstance(out, MerlBrdf) and out.format == "merl"
    raw, raw0 = out.raw, m.raw
    assert np.array_equal(raw[raw0 < 0], raw0[raw0 < 0])  # unmeasured stay -1
    idx = np.random.default_rng(1).choice(N_BINS, 5000, replace=False)
    wi, wo = (d[idx] for d in m.directions)
    q = GGX.check(p, base=fitp)
    c = m.coefficients[idx]
    want = np.maximum(0, c + m.factors * (GGX.evaluate(q, wi, wo) - GGX.evaluate(fitp, wi, wo)))
    want = np.where(m.valid[idx], want, c)
    assert np.allclose(out.coefficients[idx], want, rtol=1e-10, atol=1e-12)
    # Results are independent of later edits (the editor reuses its work buffer).
    kept = out.to_bytes()
    ed.apply({"roughness": 0.5})
    ed.apply({"specular": (0.1, 0.1, 0.1)})
    assert out.to_bytes() == kept
    serial = EditSession(m, "ggx", fitp, parallel=False, transfer="additive")
    for params in (p, {"specular": (0.3, 0.6, 0.9)}):
        assert np.array_equal(serial.coefficients(params), ed.coefficients(params))
    assert serial.clamped_fraction({"roughness": 0.05}) == pytest.approx(
        ed.clamped_fraction({"roughness": 0.05}), rel=1e-12)


def test_concurrent_edits_from_threads(merl_case):
    from concurrent.futures import ThreadPoolExecutor

    m, fitp = merl_case
    ed = EditSession(m, "ggx", fitp)  # a full table: the parallel kernels
    params = [{"roughness": r, "specular": (r, 0.5, 0.2)} for r in (0.1, 0.4)]
    params += [{"specular": (0.2, 0.3, r)} for r in (0.1, 0.4)]
    want = [ed.apply(p).to_bytes() for p in params]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda p: ed.apply(p).to_bytes(), params * 2))
    assert got == want * 2


@pytest.mark.realdata
@pytest.mark.slow
def test_real_merl_material_hue_edit(merl_from_nbrdf):
    from brdf_usd.colour import hue_rotate
    from brdf_usd.measured import load

    m = load(merl_from_nbrdf("gold-metallic-paint"))
    fitp = {"diffuse": (0.01, 0.006, 0.0005), "specular": (0.6, 0.45, 0.15), "roughness": 0.3}
    ed = EditSession(m, "ggx", fitp, transfer="additive")
    assert ed.apply({}).to_bytes() == m.to_bytes()
    spec = tuple(hue_rotate(fitp["specular"], 180.0))
    out = ed.apply({"specular": spec})
    assert np.array_equal(out.raw[m.raw < 0], m.raw[m.raw < 0])
    assert np.all(out.raw[m.raw >= 0] >= 0)
    # The rotation moved the specular colour toward blue: blue gains where the lobe is strong.
    valid = m.valid.all(axis=1)
    gain = (out.coefficients - m.coefficients)[valid] / m.factors
    assert gain[:, 2].sum() > 0 > gain[:, 0].sum()


@pytest.mark.realdata
def test_real_rgl_file_with_negative_noise(rgl_dir):
    from brdf_usd.measured import load

    m = load(rgl_dir / "chm_mint_rgb.bsdf")
    neg = m.valid & (m.coefficients < 0)
    assert neg.any()  # this file holds negative measurement noise
    fitp = {"diffuse": (0.2, 0.5, 0.4), "specular": (0.05, 0.05, 0.05), "roughness": 0.2}
    ed = EditSession(m, "ggx", fitp)
    assert ed.apply({}).to_bytes() == m.to_bytes()
    assert ed.apply({"roughness": 0.2}, "auto").to_bytes() == m.to_bytes()
    for p in ({"roughness": 0.1}, {"diffuse": (0.3, 0.2, 0.4)}, {"diffuse": (0, 0, 0)}):
        out = ed.apply(p)
        assert type(out) is type(m)
        got = out.coefficients
        assert np.array_equal(got[~m.valid], m.coefficients[~m.valid])
        assert np.all(got[neg] >= m.coefficients[neg])  # never below min(0, c)
        assert np.all(got[m.valid & ~neg] >= 0)
        slow = EditSession(m, "ggx", fitp, kernels=False).coefficients(p)
        # (c - s rho_f) + s rho_e against c + s (rho_e - rho_f): rounding of the larger terms;
        # the file stores float32, so the table itself agrees to float32 precision.
        assert np.allclose(ed.coefficients(p), slow, rtol=1e-10,
                           atol=1e-10 * np.abs(m.coefficients).max())
        assert np.allclose(got, slow, rtol=2e-7, atol=1e-12)



@pytest.mark.realdata
def test_an_rgl_lobe_edit_with_the_auto_blend_takes_the_default_eps(rgl_dir):
    # the front re-places an RGL lobe edit; the auto blend is resolved on a session that was
    # handed the front's default eps unresolved (a placeholder), which it refused
    from brdf_usd.edit.transfer import EPS_REL
    from brdf_usd.measured import load

    m = load(rgl_dir / "chm_mint_rgb.bsdf")
    fit = {"model": "ggx", "params": {"diffuse": (0.2, 0.5, 0.4),
                                      "specular": (0.05, 0.05, 0.05), "roughness": 0.2}}
    out = edit(m, fit, {"roughness": 0.3}, blend="auto")
    assert out.to_bytes() == edit(m, fit, {"roughness": 0.3}, blend="auto",
                                  eps=EPS_REL).to_bytes()

# -- bad input --------------------------------------------------------------------------------


def test_bad_input_names_the_problem():
    m, truth = small_table()
    ed = EditSession(m, "ggx", truth)
    with pytest.raises(UnknownParameterError, match="'diffuse', 'specular' or 'roughness'"):
        ed.apply({"glossiness": 0.2})
    with pytest.raises(UnknownParameterError, match="glossiness"):
        edit(m, make_fit("ggx", truth), {"glossiness": 0.2})
    with pytest.raises(ParameterValueError, match=r"roughness.*outside its bounds"):
        ed.apply({"roughness": 1.5})
    with pytest.raises(ParameterValueError, match="specular"):
        ed.apply({"specular": (0.1, 0.2)})
    for blend in (1.5, -0.1, float("nan"), "sometimes", True, None, [0.5]):
        with pytest.raises(ParameterValueError, match="'auto' or a number in \\[0, 1\\]"):
            ed.apply({"roughness": 0.2}, blend)
        with pytest.raises(ParameterValueError, match="blend"):
            edit(m, make_fit("ggx", truth), {"roughness": 0.2}, blend)
    with pytest.raises(ParameterValueError, match="expected a Fit"):
        edit(m, {"roughness": 0.3}, {"roughness": 0.2})
    with pytest.raises(ParameterValueError, match="expected a Fit"):
        edit(m, None, {"roughness": 0.2})
    as_dict = make_fit("ggx", truth).to_dict()
    want = ed.apply({"roughness": 0.2}).to_bytes()
    assert edit(m, as_dict, {"roughness": 0.2}).to_bytes() == want
    assert check_blend("0.25") == 0.25 and check_blend(" AUTO ") == "auto" and check_blend(1) == 1.0


# -- edit deltas ------------------------------------------------------------------------------

BASE = {"diffuse": (0.3, 0.2, 0.1), "specular": (0.7, 0.5, 0.3), "roughness": 0.4}


def test_deltas_round_trip_and_spaces():
    from brdf_usd.colour import hue_rotate

    edited = {"diffuse": (0.1, 0.2, 0.3), "specular": tuple(hue_rotate(BASE["specular"], 200)),
              "roughness": 0.2}
    d = edit_deltas("ggx", BASE, edited)
    assert set(d) == {"diffuse", "specular", "roughness"}
    assert d["roughness"] == pytest.approx(math.log(0.5))
    assert d["specular"][0] == pytest.approx(-160.0, abs=1e-6)
    assert abs(d["specular"][1]) < 1e-9 and abs(d["specular"][2]) < 1e-12
    back = apply_deltas("ggx", BASE, d)
    for k in edited:
        assert np.allclose(back[k], edited[k], rtol=1e-12, atol=1e-12)
    # Unchanged parameters carry no delta, and no delta means the base.
    assert edit_deltas("ggx", BASE, {"roughness": 0.2}) == {"roughness": d["roughness"]}
    assert apply_deltas("ggx", BASE, {}) == GGX.check(BASE)


def test_intent_carries_over_to_a_new_base():
    from brdf_usd.colour import rgb_to_lch

    edited = {"roughness": 0.2, "specular": (0.7, 0.45, 0.35)}
    d = edit_deltas(GGX, BASE, edited)
    new_base = {"diffuse": (0.25, 0.2, 0.2), "specular": (0.5, 0.5, 0.6), "roughness": 0.6}
    out = apply_deltas(GGX, new_base, d)
    assert out["roughness"] == pytest.approx(0.3)  # x0.5 stays x0.5
    before, after = rgb_to_lch(BASE["specular"]), rgb_to_lch(edited["specular"])
    new0, new1 = rgb_to_lch(new_base["specular"]), rgb_to_lch(out["specular"])
    turn = lambda a, b: (b - a + 180) % 360 - 180  # noqa: E731
    assert turn(new0[2], new1[2]) == pytest.approx(turn(before[2], after[2]), abs=1e-6)
    assert new1[0] - new0[0] == pytest.approx(after[0] - before[0], abs=1e-12)
    assert out["diffuse"] == new_base["diffuse"]


def test_linear_space_deltas_are_additive():
    toy = Model("toy", (GGX.parameters[0], GGX.parameters[1],
                        Parameter("roughness", "scalar", (0.01, 1.0), 0.3, "linear")),
                GGX.rho, GGX.basis, GGX.to_linear, GGX.from_linear)
    d = edit_deltas(toy, BASE, {"roughness": 0.5})
    assert d == {"roughness": pytest.approx(0.1)}
    assert apply_deltas(toy, {"roughness": 0.7}, d)["roughness"] == pytest.approx(0.8)
    # Colours in a linear or log space: per-channel differences or log ratios.
    lin = Parameter("diffuse", "colour", (0.0, 1.0), (0.5,) * 3, "linear")
    log = Parameter("specular", "colour", (0.001, 1.0), (0.04,) * 3, "log")
    toy = Model("toy", (lin, log, GGX.parameters[2]), GGX.rho, GGX.basis, GGX.to_linear,
                GGX.from_linear)
    d = edit_deltas(toy, BASE, {"diffuse": (0.4, 0.2, 0.0), "specular": (0.35, 0.5, 0.6)})
    assert np.allclose(d["diffuse"], (0.1, 0.0, -0.1))
    assert np.allclose(d["specular"], np.log([0.5, 1.0, 2.0]))
    out = apply_deltas(toy, {"diffuse": (0.5, 0.5, 0.5), "specular": (0.2, 0.2, 0.2)}, d)
    assert np.allclose(out["diffuse"], (0.6, 0.5, 0.4))
    assert np.allclose(out["specular"], (0.1, 0.2, 0.4))
    with pytest.raises(ParameterValueError, match="specular"):
        apply_deltas(toy, {"specular": (0.6, 0.6, 0.6)}, d)  # 1.2 > 1


def test_apply_deltas_out_of_bounds_and_bad_deltas():
    with pytest.raises(ParameterValueError, match=r"roughness.*bounds.*delta"):
        apply_deltas("ggx", {"roughness": 0.6}, {"roughness": math.log(2.0)})
    with pytest.raises(ParameterValueError, match=r"diffuse.*lightness"):
        apply_deltas("ggx", {"diffuse": (0.9, 0.9, 0.9)}, {"diffuse": (0.0, 0.0, 0.2)})
    with pytest.raises(UnknownParameterError, match="'diffuse', 'specular' or 'roughness'"):
        apply_deltas("ggx", BASE, {"gloss": 0.1})
    with pytest.raises(ParameterValueError, match=r"specular.*dhue_deg"):
        apply_deltas("ggx", BASE, {"specular": (10.0, 0.0)})
    with pytest.raises(ParameterValueError, match="roughness"):
        apply_deltas("ggx", BASE, {"roughness": "half"})
    # On a bound exactly (after a log round trip) is inside.
    d = edit_deltas("ggx", {"roughness": 0.3}, {"roughness": 1.0})
    assert apply_deltas("ggx", {"roughness": 0.3}, d)["roughness"] == 1.0
    # A hue rotation that leaves the gamut keeps hue and lightness (chroma gives way).
    out = apply_deltas("ggx", BASE, {"specular": (150.0, 0.0, 0.0)})
    assert all(0.0 <= v <= 1.0 for v in out["specular"])


def test_colour_only_edit_of_a_merl_table_streams_exactly_the_formula():
    """The maskless colour pass (MERL: per-channel factors, one validity per bin)."""
    from brdf_usd.measured.synthetic import synthetic_merl

    m, _ = synthetic_merl(seed=5, preset="gold")
    fitp = MODELS["ggx"].check({"diffuse": (0.02, 0.02, 0.02), "specular": (0.9, 0.6, 0.3),
                                "roughness": 0.3})
    ed = EditSession(m, "ggx", fitp, transfer="additive")
    assert ed._fast is not None and ed._fast.stream_plan(ed.arrays) is not None
    p = {"specular": (0.3, 0.6, 0.95), "diffuse": (0.0, 0.05, 0.1)}
    wi, wo = m.directions
    q = MODELS["ggx"].check(p, base=fitp)
    delta = MODELS["ggx"].evaluate(q, wi, wo) - MODELS["ggx"].evaluate(fitp, wi, wo)
    want = np.where(m.valid, np.maximum(0.0, m.coefficients + m.factors * delta), m.coefficients)
    out = ed.apply(p)
    np.testing.assert_allclose(out.coefficients, want, rtol=1e-10, atol=1e-9)
    assert np.array_equal(out.raw[~m.valid.T], m.raw[~m.valid.T])  # -1 stays -1, bit for bit


@pytest.mark.parametrize("valid", [
    [True] * 7, [False] * 7, [False, True, True, False, False, True, False],
    [True, False, True, True, False, False, True],
])
def test_measured_runs_index_every_measured_sample_once(valid):
    from brdf_usd.edit._linear_kernels import measured_runs, run_groups

    v = np.array(valid)
    runs = measured_runs(v)
    covered = np.zeros(v.size, bool)
    packed = []
    for start, stop, offset in runs:
        assert start < stop and offset == len(packed)
        covered[start:stop] = True
        packed.extend(range(start, stop))
    assert np.array_equal(covered, v) and packed == list(np.flatnonzero(v))
    g = run_groups(runs, size=2)
    assert g[0] == 0 and g[-1] == len(runs) and np.all(np.diff(g) >= 0) and len(g) >= 2
    # the pass over the runs: the formula on measured samples, c itself elsewhere
    from brdf_usd.edit._linear_kernels import _lin_runs_par, _lin_runs_range

    rng = np.random.default_rng(1)
    c = rng.normal(size=(3, v.size))
    s, dx = np.array([[2.0], [3.0], [0.5]]), rng.normal(size=(2, 3))
    basis = rng.random((2, v.size))
    want = np.where(v, np.maximum(c + s * (dx.T @ basis), np.minimum(c, 0.0)), c)
    packed = np.ascontiguousarray(basis[:, v])
    for run in (lambda out: _lin_runs_par(g, runs, c, s, packed, dx, True, out),
                lambda out: _lin_runs_range(0, len(runs), runs, c, s, packed, dx, True, out)):
        out = np.full_like(c, np.nan)
        run(out)
        np.testing.assert_allclose(out, want, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("parallel", [True, False])
@pytest.mark.slow
def test_a_reused_buffer_gives_the_same_table_as_a_new_editor(parallel):
    """Every pass keeps unmeasured coefficients, so the colour pass may skip them in a reused
    buffer: whatever edit came before, the result is the one a new editor gives."""
    from brdf_usd.measured.synthetic import synthetic_merl

    m, _ = synthetic_merl(seed=7, preset="gold")
    fitp = {"diffuse": (0.02, 0.02, 0.02), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}
    ed = EditSession(m, "ggx", fitp, parallel=parallel)
    edits = [({"roughness": 0.1}, 0.0), ({"specular": (0.2, 0.6, 0.9)}, 0.0),
             ({"roughness": 0.5, "diffuse": (0.3, 0.1, 0.1)}, 0.5),
             ({"diffuse": (0.4, 0.4, 0.1)}, 0.0),
             ({"specular": (0.1, 0.1, 0.1)}, 1.0), ({"specular": (0.95, 0.9, 0.1)}, 0.0)]
    for params, blend in edits:
        got = ed.apply(params, blend).to_bytes()  # dropped at once: the buffer is reused
        assert got == EditSession(m, "ggx", fitp, parallel=parallel).apply(params, blend).to_bytes()


def test_results_the_caller_keeps_are_never_overwritten_by_later_edits():
    from brdf_usd.measured.synthetic import synthetic_merl

    m, _ = synthetic_merl(seed=6, preset="gold")
    fitp = {"diffuse": (0.02, 0.02, 0.02), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}
    ed = EditSession(m, "ggx", fitp)
    first = ed.apply({"specular": (0.2, 0.6, 0.9)})
    kept = first.to_bytes()
    view = ed.apply({"specular": (0.5, 0.5, 0.5)}).coefficients  # result dropped, view kept
    view_copy = view.copy()
    for p in ({"specular": (0.9, 0.1, 0.1)}, {"roughness": 0.2}, {"diffuse": (0.3, 0.3, 0.3)}):
        ed.apply(p)  # dropped at once: its buffer may be reused
    assert first.to_bytes() == kept
    assert np.array_equal(view, view_copy)


@pytest.mark.slow
def test_threads_editing_at_once_never_share_a_buffer():
    from concurrent.futures import ThreadPoolExecutor

    from brdf_usd.measured.synthetic import synthetic_merl

    m, _ = synthetic_merl(seed=8, preset="gold")
    fitp = {"diffuse": (0.02, 0.02, 0.02), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}
    edits = [{"specular": (0.2, 0.6, 0.9)}, {"diffuse": (0.3, 0.1, 0.1)}, {"roughness": 0.2}]
    want = [EditSession(m, "ggx", fitp).apply(p).to_bytes() for p in edits]
    ed = EditSession(m, "ggx", fitp)

    def run(k):
        return [ed.apply(edits[(k + i) % 3]).to_bytes() == want[(k + i) % 3] for i in range(6)]

    with ThreadPoolExecutor(3) as pool:
        assert all(all(ok) for ok in pool.map(run, range(3)))


def test_edit_request_is_the_one_request_path():
    """Numbers in, deltas out: set replaces a delta, offsets replace one component of a colour's
    perceptual delta, old deltas are kept, an all-zero offset is no delta."""
    from brdf_usd.edit import edit_request

    m = MODELS["ggx"]
    base = m.check({"diffuse": (0.2, 0.3, 0.4), "specular": (0.5, 0.4, 0.3), "roughness": 0.5})
    d = edit_request(m, base, set={"roughness": 0.25}, hue={"specular": 60.0})
    assert d == {"roughness": pytest.approx(math.log(0.5)), "specular": (60.0, 0.0, 0.0)}
    d = edit_request(m, base, saturation={"specular": -0.1}, old_deltas=d)
    assert d["specular"] == (60.0, -0.1, 0.0) and "roughness" in d
    d = edit_request(m, base, set={"roughness": 0.5}, hue={"specular": 0.0},
                     saturation={"specular": 0.0}, old_deltas=d)
    assert d == {}
    with pytest.raises(ParameterValueError, match="hue roughness: not a colour parameter"):
        edit_request(m, base, hue={"roughness": 10.0})
    with pytest.raises(ParameterValueError, match="lightness diffuse: 'x' is not a number"):
        edit_request(m, base, lightness={"diffuse": "x"})
    with pytest.raises(ParameterValueError, match="roughness"):
        edit_request(m, base, set={"roughness": 3.0})
    with pytest.raises(UnknownParameterError):
        edit_request(m, base, set={"nope": 1.0})
