"""The editor's second request and its views, over a real server: the verdict and BRDF slice of
``POST /api/check`` against direct evaluation, the residual image against a render made here,
and the preview without its verdict (what the page asks while a slider moves)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from .conftest import GOLD
from .test_api import client_stage, png

EDIT = {"prim": GOLD, "set": {"roughness": 0.2}, "hue": {"specular": 40}, "blend": 0.3}


def _editor(client):
    """An EditSession made here from the stage's own file and fit (not the server's)."""
    from brdf_usd.edit import EditSession
    from brdf_usd.measured import load
    from brdf_usd.usd import author as A
    from brdf_usd.usd.stage import get_material, open_stage

    stage = open_stage(client_stage(client))
    m = get_material(stage, GOLD)
    fit = A.read_fit(m.prim, "ggx")
    return EditSession(load(m.require_file()), "ggx", fit.params, prepare=False,
                       fit_error=fit.error if fit.metric == "log" else None)


def test_check_slice_equals_direct_evaluation_and_its_verdict_the_previews(client):
    from brdf_usd.models import MODELS

    status, c = client.post("/api/check", EDIT)
    assert status == 200, c
    s = c["slice"]
    assert s["theta_i"] == 45.0 and s["theta_o"][0] == -89.0 and s["theta_o"][-1] == 89.0
    # the incident plane, built here from the angles the reply names
    ti = math.radians(s["theta_i"])
    to = np.radians(s["theta_o"])
    wi = np.array([math.sin(ti), 0.0, math.cos(ti)])
    wo = np.stack([np.sin(to), np.zeros_like(to), np.cos(to)], axis=-1)
    status, p = client.post("/api/preview", EDIT)  # the same state, verdict included
    assert status == 200
    editor = _editor(client)
    ggx = MODELS["ggx"]
    fit, edited = p["fit"], p["edited"]
    np.testing.assert_allclose(s["measured"], editor.measured.evaluate(wi, wo), rtol=1e-12)
    np.testing.assert_allclose(s["fit"], ggx.evaluate(fit, wi, wo), rtol=1e-12)
    np.testing.assert_allclose(s["edited_fit"], ggx.evaluate(edited, wi, wo), rtol=1e-12)
    table = editor.apply(edited, 0.3)
    np.testing.assert_allclose(s["edited"], table.evaluate(wi, wo), rtol=1e-9, atol=1e-12)
    # the narrower lobe peaks at the mirror direction and higher than the fit's
    lum = np.array(s["edited_fit"]) @ [0.2126, 0.7152, 0.0722]
    assert abs(s["theta_o"][int(np.argmax(lum))] + 45.0) <= 1.0
    assert max(lum) > max(np.array(s["fit"]) @ [0.2126, 0.7152, 0.0722])
    # the verdict is the preview's own (the one the CLI prints: tests/test_verdict.py)
    assert c["plausibility"] == p["plausibility"]
    assert c["clamped_fraction"] == p["clamped_fraction"] and c["blend"] == 0.3


def test_check_refuses_a_bad_incident_angle(client):
    for bad in (95, -1, "45", None):
        status, r = client.post("/api/check", {**EDIT, "theta_i": bad})
        assert status == 400 and "theta_i" in r["error"], r


def test_preview_without_verdict_leaves_the_table_wide_work_to_the_check(client):
    status, r = client.post("/api/preview", {**EDIT, "verdict": False})
    assert status == 200 and r["render_error"] is None
    assert r["plausibility"] is None and r["clamped_fraction"] is None
    assert r["images"]["edited"].startswith("data:image/png;base64,")
    # an auto blend needs the share of the residual the transfer changes: computed then
    status, a = client.post("/api/preview", {**EDIT, "blend": "auto", "verdict": False})
    assert a["clamped_fraction"] is not None and a["plausibility"] is None
    status, r = client.post("/api/preview", {**EDIT, "verdict": "no"})
    assert status == 400 and "'verdict'" in r["error"]


def test_residual_is_the_edited_table_minus_the_edited_fit_per_pixel(client, tmp_path):
    from brdf_usd.render.previews import Renderer, Shading

    status, r = client.post("/api/preview", {**EDIT, "verdict": False})
    assert status == 200
    editor = _editor(client)
    edited = r["edited"]
    with Renderer(r["size"]) as gl:  # the two renders, made here
        a = gl.render(Shading.for_editor(editor, edited, 0.3))
        b = gl.render(Shading("analytic", "ggx", edited))
    w = np.array([0.2126, 0.7152, 0.0722])
    res = np.abs(a[..., :3] @ w - b[..., :3] @ w)
    v = res[np.isfinite(res) & (res > 0)]
    assert r["residual_max"] == pytest.approx(np.percentile(v, 99.5), rel=1e-3)
    picture = png(r["images"]["residual"], tmp_path, "residual")
    assert picture.shape == (r["size"], r["size"], 3)
    off = a[..., 3] == 0  # around the sphere: black
    assert picture[off].max() == 0.0
    # the brightest residuals are the brightest pixels of the map, the smallest the darkest
    lum = picture @ w
    on = ~off
    hi = on & (res >= r["residual_max"])
    lo = on & (res <= np.percentile(res[on], 5))
    assert hi.any() and lo.any() and lum[hi].mean() > 0.8 and lum[lo].mean() < 0.1


def test_a_check_asked_before_a_later_preview_is_skipped(server, client):
    import threading
    import time

    gate, holding = threading.Event(), threading.Event()

    def hold():
        holding.set()
        gate.wait(60)

    blocker = threading.Thread(target=server.call, args=(hold,))  # holds the work thread
    blocker.start()
    replies: dict = {}
    try:
        assert holding.wait(60)
        g0 = server.generation
        a = threading.Thread(target=lambda: replies.update(check=client.post("/api/check", EDIT)))
        a.start()
        deadline = time.monotonic() + 30
        while server._work._work_queue.qsize() < 1 and time.monotonic() < deadline:
            time.sleep(0.005)
        b = threading.Thread(target=lambda: replies.update(
            preview=client.post("/api/preview", {**EDIT, "verdict": False})))
        b.start()
        while server.generation == g0 and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        gate.set()
        blocker.join(30)
    a.join(60)
    b.join(60)
    assert replies["check"] == (200, {"superseded": True})
    assert replies["preview"][0] == 200 and replies["preview"][1]["images"]["edited"]
    status, c = client.post("/api/check", EDIT)  # asked after it: answered in full
    assert status == 200 and "plausibility" in c


def test_every_end_of_every_offset_slider_is_a_valid_edit(client):
    from brdf_usd.colour import rgb_to_lch

    status, m = client.get(f"/api/material?prim={GOLD}")
    assert status == 200
    for p in (p for p in m["parameters"] if p["control"] == "hsl"):
        for key, (lo, hi) in p["ranges"].items():
            assert lo <= 0.0 <= hi  # the page maps each side onto half the track: 0 centred
            for end in (lo, hi):
                status, r = client.post("/api/preview", {"prim": GOLD, key: {p["name"]: end},
                                                         "verdict": False})
                assert status == 200, (p["name"], key, end, r)
                assert all(np.isfinite(r["edited"][p["name"]]))
        # the lightness ends are black and the lightest grey the bounds allow
        L = rgb_to_lch(p["fit"])[0]
        assert L + p["ranges"]["lightness"][0] == pytest.approx(0.0, abs=1e-9)


def test_the_edits_own_residual_is_the_edited_fit_minus_the_fit(client, tmp_path):
    from brdf_usd.render.previews import Renderer, Shading

    status, r = client.post("/api/preview", {**EDIT, "verdict": False, "residual": "edit"})
    assert status == 200 and r["residual"] == "edit"
    with Renderer(r["size"]) as gl:
        a = gl.render(Shading("analytic", "ggx", r["edited"]))
        b = gl.render(Shading("analytic", "ggx", r["fit"]))
    w = np.array([0.2126, 0.7152, 0.0722])
    res = np.abs(a[..., :3] @ w - b[..., :3] @ w)
    assert r["residual_max"] == pytest.approx(np.percentile(res[res > 0], 99.5), rel=1e-3)
    # the other images are the same as with the default residual (the fit is drawn for it only)
    status, t = client.post("/api/preview", {**EDIT, "verdict": False})
    assert t["residual"] == "table" and t["residual_max"] != r["residual_max"]
    assert t["images"]["edited"] == r["images"]["edited"]
    assert t["images"]["analytic"] == r["images"]["analytic"]
    # no edit: the edit's residual is nothing at all, the map's bottom colour (0, 0, 4)/255
    status, same = client.post("/api/preview", {"prim": GOLD, "verdict": False,
                                                "residual": "edit"})
    assert png(same["images"]["residual"], tmp_path, "none").max() <= 4.5 / 255
    status, bad = client.post("/api/preview", {**EDIT, "residual": "fit"})
    assert status == 400 and "'table' or 'edit'" in bad["error"], bad
