"""The editor's JSON API against a real server on a real stage (urllib, no browser)."""

from __future__ import annotations

import base64
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from .conftest import GOLD, PLASTIC, SATIN, Client


def png(data_url: str, tmp_path: Path, name: str) -> np.ndarray:
    """Pixels (H, W, 3) in [0, 1] of a PNG data URL, decoded by OpenImageIO."""
    from brdf_usd.render.images import read_image

    head, b64 = data_url.split(",", 1)
    assert head == "data:image/png;base64"
    path = tmp_path / f"{name}.png"
    path.write_bytes(base64.b64decode(b64))
    pixels, _ = read_image(path)
    return pixels[..., :3]


def test_materials_lists_every_measured_material_with_its_current_fits(client, server):
    status, data = client.get("/api/materials")
    assert status == 200
    by_path = {m["path"]: m for m in data["materials"]}
    assert list(by_path) == [GOLD, PLASTIC, SATIN]
    assert by_path[GOLD]["models"] == ["ggx", "ashikhmin_shirley"]
    assert by_path[PLASTIC]["models"] == ["ggx"] and by_path[PLASTIC]["problem"] is None
    # the satin's fit was made on other content: not offered, and the problem says what to run
    assert by_path[SATIN]["models"] == [] and by_path[SATIN]["stale_models"] == ["ggx"]
    assert "usdbrdf fit" in by_path[SATIN]["problem"]
    assert data["edits_layer"].endswith("shot.edits.usda")


def test_material_exposes_the_model_spec_the_fit_and_no_edit(client):
    from brdf_usd.models import MODELS
    from brdf_usd.usd import author as A
    from brdf_usd.usd.stage import get_material, open_stage

    status, m = client.get(f"/api/material?prim={GOLD}")
    assert status == 200 and m["model"] == "ggx" and not m["has_edit"]
    spec = MODELS["ggx"].parameters
    assert [p["name"] for p in m["parameters"]] == [p.name for p in spec]
    for p, s in zip(m["parameters"], spec, strict=True):
        assert tuple(p["bounds"]) == s.bounds and p["space"] == s.space
    controls = {p["name"]: p["control"] for p in m["parameters"]}
    assert controls == {"diffuse": "hsl", "specular": "hsl", "roughness": "log"}
    stage = open_stage(client_stage(client))
    fit = A.read_fit(get_material(stage, GOLD).prim, "ggx")
    assert m["fit"]["params"]["roughness"] == pytest.approx(fit.params["roughness"], rel=0)
    # the stored state of an unedited material is the fit itself
    s = m["stored"]
    assert s["set"] == {"roughness": fit.params["roughness"]}
    assert s["hue"] == {"diffuse": 0.0, "specular": 0.0} and s["blend"] == 0.0
    # the lightness slider of the specular spans the greys inside [0, 1] (Oklab L 0 to ~1)
    from brdf_usd.colour import rgb_to_lch

    L = rgb_to_lch(fit.params["specular"])[0]
    lo, hi = next(p for p in m["parameters"] if p["name"] == "specular")["ranges"]["lightness"]
    assert L + lo == pytest.approx(0.0, abs=1e-9) and L + hi == pytest.approx(1.0, abs=1e-5)
    # another fitted model is offered with its own spec
    status, a = client.get(f"/api/material?prim={GOLD}&model=ashikhmin_shirley")
    assert status == 200
    assert {p["name"]: p["control"] for p in a["parameters"]}["exponent"] == "log"


def client_stage(client: Client) -> str:
    return client.get("/api/materials")[1]["stage"]


def test_identity_preview_is_the_measurement_and_hue_rotation_turns_gold_blue(
        client, tmp_path):
    status, same = client.post("/api/preview", {"prim": GOLD})
    assert status == 200 and same["render_error"] is None
    assert same["deltas"] == {} and same["clamped_fraction"] == 0.0 and same["blend"] == 0.0
    measured = png(same["images"]["measured"], tmp_path, "measured")
    edited = png(same["images"]["edited"], tmp_path, "same")
    assert measured.shape == (64, 64, 3)
    assert np.abs(edited - measured).max() <= 1.5 / 255  # no edit: the measurement as it is

    status, blue = client.post("/api/preview", {"prim": GOLD, "hue": {"specular": 180}})
    assert status == 200
    rotated = png(blue["images"]["edited"], tmp_path, "rotated")
    sphere = measured.sum(axis=-1) > 0.02 + 3 * measured[0, 0].mean()  # lit sphere pixels
    assert sphere.sum() > 50
    r0, _, b0 = measured[sphere].mean(axis=0)
    r1, _, b1 = rotated[sphere].mean(axis=0)
    assert r0 > b0 and b1 > r1  # gold's warm highlights are now cool
    # a hue rotation keeps the Oklab lightness and chroma of the specular colour
    from brdf_usd.colour import rgb_to_lch

    before = rgb_to_lch(blue["fit"]["specular"])
    after = rgb_to_lch(blue["edited"]["specular"])
    assert after[0] == pytest.approx(before[0], abs=1e-9)
    # (chroma out of gamut is reduced at constant hue and lightness)
    assert (after[2] - before[2]) % 360 == pytest.approx(180, abs=1e-6)
    assert after[1] <= before[1] + 1e-9
    assert blue["deltas"] == {"specular": [180.0, 0.0, 0.0]}
    assert blue["swatches"]["specular"]["edited"] != blue["swatches"]["specular"]["fit"]


def test_narrowing_the_lobe_clamps_and_auto_blend_follows(client):
    from brdf_usd.edit import auto_blend

    status, r = client.post("/api/preview", {"prim": GOLD, "set": {"roughness": 0.05},
                                             "blend": "auto"})
    assert status == 200
    assert r["clamped_fraction"] > 0.0  # the narrower lobe digs below zero off its peak
    assert r["blend_mode"] == "auto" and r["blend"] == auto_blend(r["clamped_fraction"])
    status, fixed = client.post("/api/preview", {"prim": GOLD, "set": {"roughness": 0.05},
                                                 "blend": 0.4})
    assert fixed["blend"] == 0.4 and fixed["clamped_fraction"] == r["clamped_fraction"]
    # the verdict is that of the edited table itself, as publish writes and judges it
    from brdf_usd.measured import load
    from brdf_usd.physics import verdict
    from brdf_usd.usd import author as A
    from brdf_usd.usd.ops import edited_table, log_error
    from brdf_usd.usd.stage import get_material, open_stage

    stage = open_stage(client_stage(client))
    mat = get_material(stage, GOLD)
    table = load(mat.require_file())
    assert fixed["transfer"] == "auto"  # the default
    base = A.read_fit(mat.prim, "ggx")
    edited = edited_table(table, "ggx", base.params, log_error(base), fixed["edited"], 0.4,
                          "auto")
    ref = verdict(edited, table)
    got = fixed["plausibility"]["edited"]
    assert got["max_albedo"] == pytest.approx(ref.max_albedo, rel=1e-12)
    assert got["reciprocity_error"] == pytest.approx(ref.reciprocity_error, rel=1e-12)
    assert got["ok"] == ref.ok == fixed["plausibility"]["ok"]


def test_plausibility_flags_an_edit_that_reflects_more_than_it_receives(client):
    status, ok = client.post("/api/preview", {"prim": PLASTIC})
    assert status == 200 and ok["plausibility"]["ok"]
    # a white Lambertian diffuse (albedo 1) plus a specular lobe reflects more than 1; the
    # lightness slider's top end is the brightest grey inside the bounds: white
    _, m = client.get(f"/api/material?prim={PLASTIC}")
    top = next(p for p in m["parameters"] if p["name"] == "diffuse")["ranges"]["lightness"][1]
    status, bad = client.post("/api/preview", {"prim": PLASTIC,
                                               "lightness": {"diffuse": top},
                                               "saturation": {"diffuse": -1.0}})
    assert status == 200, bad
    over, _ = client.post("/api/preview", {"prim": PLASTIC, "lightness": {"diffuse": top + 0.01}})
    assert over == 400
    assert bad["edited"]["diffuse"] == pytest.approx((1.0, 1.0, 1.0), abs=1e-6)
    report = bad["plausibility"]
    assert not report["ok"] and not report["edited"]["ok"] and not report["model"]["ok"]
    assert min(report["model"]["max_albedo"]) > 1.01
    assert any("albedo" in msg for msg in report["edited"]["messages"])


@pytest.mark.parametrize(("path", "body", "status", "needles"), [
    ("/api/material?prim=/World/Looks/nope", None, 400, [GOLD, PLASTIC, SATIN]),
    ("/api/material", None, 400, ["prim", GOLD]),
    (f"/api/material?prim={GOLD}&model=phong", None, 400, ["phong", "ggx", "abc"]),
    (f"/api/material?prim={PLASTIC}&model=abc", None, 400, ["no 'abc' fit", "ggx"]),
    (f"/api/material?prim={SATIN}", None, 400, ["changed since", "usdbrdf fit"]),
    (f"/api/material?prim={GOLD}&colour=red", None, 400, ["colour", "prim"]),
    ("/api/preview", {"prim": GOLD, "set": {"roughness": 5}}, 400, ["roughness", "[0.01, 1.0]"]),
    ("/api/preview", {"prim": GOLD, "set": {"rough": 0.1}}, 400, ["rough", "roughness"]),
    ("/api/preview", {"prim": GOLD, "set": {"roughness": "x"}}, 400, ["roughness", "number"]),
    ("/api/preview", {"prim": GOLD, "hue": {"roughness": 10}}, 400, ["roughness", "specular"]),
    ("/api/preview", {"prim": GOLD, "lightness": {"specular": 0.5}}, 400,
     ["specular", "lightness"]),
    ("/api/preview", {"prim": GOLD, "blend": 2}, 400, ["blend", "auto"]),
    ("/api/preview", {"prim": GOLD, "size": 4}, 400, ["size", "32"]),
    ("/api/preview", {"prim": GOLD, "colour": 1}, 400, ["colour", "hue"]),
    ("/api/preview", {"prim": "/World/Looks/nope"}, 400, ["nope", GOLD]),
    ("/api/save", {"prim": GOLD, "set": {"roughness": -1}}, 400, ["roughness"]),
    ("/api/save", {"prim": GOLD, "transfer": "multiply"}, 400, ["additive", "ratio", "auto"]),
    ("/api/preview", {"prim": GOLD, "transfer": 2}, 400, ["valid transfers"]),
    ("/api/preview", [1, 2], 400, ["JSON object"]),
    ("/api/nothing", None, 404, ["/api/preview", "/api/save"]),
    ("/api/save", None, 405, ["POST"]),
])
def test_bad_requests_answer_json_naming_the_problem(client, path, body, status, needles):
    got, data = client.post(path, body) if body is not None else client.get(path)
    assert got == status, data
    assert set(data) == {"error", "status"} and "Traceback" not in data["error"]
    for n in needles:
        assert n in data["error"], (n, data["error"])
    assert client.get("/api/materials")[0] == 200  # and the server keeps running


def test_malformed_posts_and_foreign_hosts_are_refused(client):
    status, data = client.post("/api/preview", raw=b"{not json")
    assert status == 400 and "not valid JSON" in data["error"]
    status, data = client.post("/api/preview", raw=b'{"prim": NaN}')
    assert status == 400
    status, data = client.post("/api/quit", raw=b"{}", headers={"Content-Type": "text/plain"})
    assert status == 400 and "application/json" in data["error"]  # no cross-site form posts
    status, data = client.json("/api/materials", headers={"Host": "evil.example:80"})
    assert status == 403 and "Host" in data["error"]


def test_page_and_its_files_are_served(client):
    status, ctype, html = client.call("/")
    assert status == 200 and ctype.startswith("text/html")
    assert b'src="/editor.js"' in html and b'href="/editor.css"' in html
    for name, kind in (("/editor.js", "text/javascript"), ("/editor.css", "text/css")):
        status, ctype, body = client.call(name)
        assert status == 200 and ctype.startswith(kind) and len(body) > 500


def test_save_equals_the_cli_edit_and_writes_only_the_edits_layer(editor_asset, stage_copy,
                                                                   tmp_path):
    from brdf_usd.cli import main
    from brdf_usd.editor import EditorServer
    from brdf_usd.usd import author as A
    from brdf_usd.usd import ops
    from brdf_usd.usd.stage import get_material, open_stage

    from .conftest import copy_asset

    own = [stage_copy.parent / "asset" / n for n in ("looks.usda", "geo.usda")] + [stage_copy]
    before = {p: p.read_bytes() for p in own}
    state = {"prim": GOLD, "set": {"roughness": 0.2}, "hue": {"specular": 120.0},
             "saturation": {"specular": -0.02}, "blend": "auto", "transfer": "ratio",
             "size": 32}
    with EditorServer(str(stage_copy), size=32) as server:
        c = Client(server.url)
        status, preview = c.post("/api/preview", state)
        assert status == 200
        status, saved = c.post("/api/save", state)
        assert status == 200 and saved["saved"]
        status, again = c.get(f"/api/material?prim={GOLD}")
    assert {p: p.read_bytes() for p in own} == before  # the asset's own layers: untouched
    edits = Path(saved["edits_layer"])
    assert edits.name == "shot.edits.usda" and "brdf:edit:specular" in edits.read_text()

    # the same edit through `usdbrdf edit STAGE --material ... --set ... --hue ...`
    cli_stage = copy_asset(editor_asset, tmp_path / "cli")
    assert main(["edit", str(cli_stage), "--material", GOLD, "--set", "roughness=0.2",
                 "--hue", "specular=120", "--saturation", "specular=-0.02",
                 "--blend", "auto", "--transfer", "ratio"]) == 0
    ours_stage, cli = open_stage(stage_copy), open_stage(cli_stage)  # prims live with them
    ours = A.read_edit(get_material(ours_stage, GOLD).prim)
    theirs = A.read_edit(get_material(cli, GOLD).prim)
    assert ours.model == theirs.model == "ggx" and ours.blend_mode == theirs.blend_mode == "auto"
    assert ours.transfer == theirs.transfer == "ratio" and preview["transfer"] == "ratio"
    assert set(ours.deltas) == set(theirs.deltas) == {"roughness", "specular"}
    for k in ours.deltas:
        assert np.allclose(ours.deltas[k], theirs.deltas[k], rtol=0, atol=1e-12)
    # what was previewed is what is stored, and the page's stored state reloads it
    _, _, stored = ops.resolve_edit(get_material(ours_stage, GOLD))
    for k, v in stored.items():
        assert np.allclose(v, preview["edited"][k], rtol=1e-12, atol=1e-15)
    assert again["has_edit"] and again["stored"]["hue"]["specular"] == 120.0
    assert again["stored"]["set"]["roughness"] == pytest.approx(0.2, rel=1e-12)
    assert again["stored"]["blend"] == "auto" and again["stored"]["transfer"] == "ratio"


def test_saving_the_fit_clears_the_edit_deltas(stage_copy):
    from brdf_usd.editor import EditorServer
    from brdf_usd.usd import author as A
    from brdf_usd.usd.stage import get_material, open_stage

    with EditorServer(str(stage_copy), size=32) as server:
        c = Client(server.url)
        assert c.post("/api/save", {"prim": PLASTIC, "hue": {"diffuse": 40}})[0] == 200
        _, m = c.get(f"/api/material?prim={PLASTIC}")
        neutral = {**m["stored"], "hue": {"diffuse": 0.0, "specular": 0.0}}
        assert c.post("/api/save", neutral)[0] == 200
    stage = open_stage(stage_copy)
    edit = A.read_edit(get_material(stage, PLASTIC).prim)
    assert edit is not None and edit.deltas == {}


def test_run_editor_serves_until_quit_and_exits_0(stage_copy):
    code = ("import sys; from brdf_usd.editor import run_editor; "
            "sys.exit(run_editor(sys.argv[1], material=sys.argv[2], open_browser=False))")
    proc = subprocess.Popen([sys.executable, "-c", code, str(stage_copy), GOLD],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("usdbrdf editor: http://127.0.0.1:"), line
        url = line.split()[2]
        assert f"prim={GOLD}" in url and "token=" in url
        c = Client(url)
        assert c.get(f"/api/material?prim={GOLD}")[0] == 200
        assert c.post("/api/quit") == (200, {"quitting": True})
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


def test_bad_stage_material_or_port_fail_before_listening(stage_copy, tmp_path, server):
    from brdf_usd.editor import EditorServer, run_editor
    from brdf_usd.errors import OutputError, ParameterValueError, PrimNotFoundError, StageError

    with pytest.raises(StageError, match="does not exist"):
        run_editor(str(tmp_path / "missing.usda"), open_browser=False)
    with pytest.raises(PrimNotFoundError, match=GOLD):
        run_editor(str(stage_copy), material="/World/Looks/nope", open_browser=False)
    with pytest.raises(ParameterValueError, match="port"):
        EditorServer(str(stage_copy), port=70000)
    busy = EditorServer(str(stage_copy), port=server.port)
    with pytest.raises(OutputError, match=str(server.port)):
        busy.start()
    busy.stop()
    t = time.perf_counter()
    assert server.wait(0.01) is False and time.perf_counter() - t < 1.0
    assert Client(server.url).get("/api/materials")[0] == 200


def test_without_egl_the_preview_still_reports_the_edit_and_says_why(editor_asset, stage_copy,
                                                                     tmp_path, monkeypatch):
    # glvnd's libEGL with no vendor library: what a machine without Mesa's EGL looks like
    monkeypatch.setenv("__EGL_VENDOR_LIBRARY_FILENAMES", str(tmp_path / "no-vendor.json"))
    probe = subprocess.run(
        [sys.executable, "-c", "from brdf_usd.render.context import egl_status as s; "
         "print(s()[0])"], capture_output=True, text=True, timeout=120)
    if probe.stdout.strip() != "False":
        pytest.skip("this libEGL ignores __EGL_VENDOR_LIBRARY_FILENAMES (not glvnd)")
    from brdf_usd.editor import EditorServer

    with EditorServer(str(stage_copy), size=32) as server:
        status, r = Client(server.url).post("/api/preview", {"prim": GOLD,
                                                             "hue": {"specular": 90}})
    assert status == 200
    assert r["images"] == {"edited": None, "analytic": None, "measured": None,
                           "residual": None}
    assert "EGL" in r["render_error"] and "install" in r["render_error"]
    assert r["deltas"] == {"specular": [90.0, 0.0, 0.0]} and r["plausibility"]["ok"]


def test_a_renderer_that_died_is_restarted_by_the_next_preview(stage_copy):
    import os
    import signal

    from brdf_usd.editor import EditorServer

    with EditorServer(str(stage_copy), size=32) as server:
        c = Client(server.url)
        assert c.post("/api/preview", {"prim": GOLD})[1]["images"]["edited"]
        child = server.session.renderer._proc
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
        status, r = c.post("/api/preview", {"prim": GOLD, "hue": {"specular": 10}})
        assert status == 200 and r["render_error"] is None and r["images"]["edited"]
        assert server.session.renderer._proc.pid != child.pid
