"""The editor's large edits through a library and its per-parameter interpolation sliders,
through the JSON API of a real server on a real stage (urllib, no browser)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from .conftest import LIB_GLOSSY, LIB_MIX, LIB_SATIN, MIX_T, Client


@pytest.fixture
def lib_server(library_copy):
    from brdf_usd.editor import EditorServer

    stage, library = library_copy
    with EditorServer(str(stage), size=32, library=str(library)) as s:
        yield s, Client(s.url), stage, library


def _stored(stage, prim):
    """(edit, library choice) stored on a material, read with pxr from the stage on disk."""
    from brdf_usd.usd import author as A
    from brdf_usd.usd.large_edit import read_choice
    from brdf_usd.usd.stage import get_material, open_stage

    held = open_stage(stage)
    mat = get_material(held, prim)
    return A.read_edit(mat.prim), read_choice(mat.prim)


def test_large_edit_through_the_library_shows_the_choice_and_saves_what_the_cli_stores(
        lib_server, library_asset, tmp_path):
    from brdf_usd.cli import main
    from brdf_usd.models.space import distance
    from brdf_usd.usd import author as A
    from brdf_usd.usd.library import Library
    from brdf_usd.usd.stage import get_material, open_stage
    from tests.usd.assets import copy_asset

    _, client, stage, library = lib_server
    status, m = client.get(f"/api/material?prim={LIB_SATIN}")
    assert status == 200, m
    assert m["library"] == str(library.resolve()) and m["choice"] is None
    assert m["stored"]["library"] is False  # no stored edit: the toggle starts off
    state = {**m["stored"], "library": True,
             "set": {**m["stored"]["set"], "roughness": 0.12}}
    status, check = client.post("/api/check", state)
    assert status == 200, check
    # glossy (roughness 0.1) is nearer than the satin's own fit: it and the original, by 1/d
    lib = Library.open(library)
    held = open_stage(stage)  # the prims live with it
    fit = A.read_fit(get_material(held, LIB_SATIN).prim, "ggx")
    d_glossy = distance("ggx", check["edited"], lib.entry("glossy").fit("ggx").params)
    d_own = distance("ggx", check["edited"], fit.params)
    w = (1 / d_glossy) / (1 / d_glossy + 1 / d_own)
    a = check["applies_to"]
    assert a["kind"] == "library" and [x["name"] for x in a["materials"]] == ["glossy"]
    assert a["materials"][0]["weight"] == pytest.approx(w, rel=1e-9)
    assert a["original_weight"] == pytest.approx(1 - w, rel=1e-9)
    # the preview says the same (the spheres show the satin's own measurement edited)
    status, prev = client.post("/api/preview", {**state, "verdict": False})
    assert status == 200 and prev["applies_to"] == a

    status, saved = client.post("/api/save", state)
    assert status == 200, saved
    assert saved["library"]["materials"][0]["name"] == "glossy"
    assert saved["stored"]["library"] is True and saved["choice"]["materials"] == \
        a["materials"]
    # the same edit on another copy through the CLI stores the same deltas and choice
    other = copy_asset(library_asset[0], tmp_path / "cli_copy")
    code = main(["edit", str(other), "--material", LIB_SATIN, "--set", "roughness=0.12",
                 "--library", str(library)])
    assert code == 0
    (e1, c1), (e2, c2) = _stored(stage, LIB_SATIN), _stored(other, LIB_SATIN)
    assert e1.deltas == e2.deltas and e1.transfer == e2.transfer and e1.blend == e2.blend
    assert c1 == c2 and c1.materials == ("glossy",)
    # reopened: the stored choice is shown (through ops.edit_choice) and the toggle starts on
    status, again = client.get(f"/api/material?prim={LIB_SATIN}")
    assert again["choice"]["materials"] == a["materials"] and again["choice"]["problem"] is None
    assert again["stored"]["library"] is True


def test_small_edit_through_the_library_keeps_the_original_and_bad_input_answers_400(
        lib_server, server):
    _, client, _, _ = lib_server
    status, m = client.get(f"/api/material?prim={LIB_SATIN}")
    state = {**m["stored"], "library": True,
             "set": {**m["stored"]["set"], "roughness": 0.31}}
    status, check = client.post("/api/check", state)
    assert status == 200, check
    assert check["applies_to"]["choice"] is None and check["applies_to"]["materials"] == []
    assert check["applies_to"]["original_weight"] == 1.0
    status, err = client.post("/api/check", {**state, "library": "yes"})
    assert status == 400 and "'library' must be true or false" in err["error"]
    # an interpolated material is edited by its t, never through a library
    status, mix = client.get(f"/api/material?prim={LIB_MIX}")
    status, err = client.post("/api/check", {**mix["stored"], "library": True})
    assert status == 400 and "interpolated" in err["error"]
    # t on a material that is no interpolation
    status, err = client.post("/api/check", {**m["stored"], "t": {"roughness": 0.5}})
    assert status == 400 and "not an interpolated material" in err["error"]
    status, err = client.post("/api/check", {**mix["stored"], "t": {"roughness": 1.5}})
    assert status == 400 and "[0, 1]" in err["error"]
    # an editor started without a library refuses the toggle
    plain = Client(server.url)
    status, g = plain.get("/api/material?prim=/World/Looks/gold")
    assert g["library"] is None and "library" not in g["stored"]
    status, err = plain.post("/api/check", {**g["stored"], "library": True})
    assert status == 400 and "--library" in err["error"]


def test_not_a_library_is_one_line_and_exit_2_before_the_server_starts(library_copy, tmp_path):
    stage, _ = library_copy
    fake = tmp_path / "library.usda"
    fake.write_text("#usda 1.0\ndef Scope \"World\" {}\n")
    before = stage.with_name("shot.edits.usda").read_bytes() \
        if stage.with_name("shot.edits.usda").exists() else None
    for lib in (fake, tmp_path / "missing.usda"):
        r = subprocess.run([sys.executable, "-m", "brdf_usd.cli", "edit", str(stage),
                            "--library", str(lib), "--no-browser"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and str(lib) in lines[0] and "Traceback" not in r.stderr
        assert "usdbrdf editor:" not in r.stdout  # no URL: nothing listened
    after = stage.with_name("shot.edits.usda").read_bytes() \
        if stage.with_name("shot.edits.usda").exists() else None
    assert after == before


def test_interpolated_material_gets_per_parameter_t_and_save_reauthors_it(
        lib_server, library_asset, tmp_path):
    from brdf_usd.edit.interpolate import interpolation_weights
    from brdf_usd.models.space import distance
    from brdf_usd.usd import author as A
    from brdf_usd.usd.interpolate import interpolate_stage
    from brdf_usd.usd.stage import get_material, open_stage
    from tests.usd.assets import copy_asset

    _, client, stage, _ = lib_server
    status, m = client.get(f"/api/material?prim={LIB_MIX}")
    assert status == 200, m
    interp = m["interpolation"]
    assert interp["sources"] == [LIB_SATIN, LIB_GLOSSY] and interp["problem"] is None
    # initialised from the stored interpolation: the t it was made with, per parameter
    assert m["stored"]["t"] == pytest.approx(MIX_T, abs=1e-6)
    held = open_stage(stage)
    fa, fb = (A.read_fit(get_material(held, p).prim, "ggx") for p in (LIB_SATIN, LIB_GLOSSY))
    _, w1, w2 = interpolation_weights("ggx", fa.params, fb.params, MIX_T)
    assert interp["weights"] == pytest.approx([w1, w2], rel=1e-12)

    t = {"diffuse": 0.3, "specular": 0.1, "roughness": 0.9}
    state = {**m["stored"], "t": t}
    status, check = client.post("/api/check", state)
    assert status == 200, check
    p_i, w1, w2 = interpolation_weights("ggx", fa.params, fb.params, t)
    assert distance("ggx", check["edited"], p_i) < 1e-6  # the previewed edit is p_I(t)
    assert check["edited"]["roughness"] == pytest.approx(
        fa.params["roughness"] * (fb.params["roughness"] / fa.params["roughness"]) ** 0.9,
        rel=1e-6)  # log space: r_A (r_B / r_A)^t
    assert check["applies_to"]["weights"] == pytest.approx([w1, w2], rel=1e-12)
    status, prev = client.post("/api/preview", {**state, "verdict": False})
    assert status == 200 and distance("ggx", prev["edited"], p_i) < 1e-6
    status, saved = client.post("/api/save", state)
    assert status == 200, saved
    assert saved["stored"]["t"] == pytest.approx(t, abs=1e-6)
    assert saved["weights"] == pytest.approx([w1, w2], rel=1e-12)
    # the re-authored material equals `usdbrdf interpolate ... -t` made anew at that t
    other = copy_asset(library_asset[0], tmp_path / "fresh")
    interpolate_stage(other, LIB_SATIN, LIB_GLOSSY, t, "mix_t")
    fresh = open_stage(other)
    new = get_material(fresh, "/World/Looks/mix_t").prim
    held = open_stage(stage)
    mix = get_material(held, LIB_MIX).prim
    e_saved, e_new = A.read_edit(mix), A.read_edit(new)
    assert e_saved.model == e_new.model and set(e_saved.deltas) == set(e_new.deltas)
    for k, v in e_new.deltas.items():
        assert e_saved.deltas[k] == pytest.approx(v, rel=1e-9, abs=1e-12)
    get = lambda prim, name: prim.GetAttribute(f"brdf:interpolate:{name}").Get()  # noqa: E731
    assert get(mix, "t") == pytest.approx(get(new, "t"), rel=1e-12)
    assert list(get(mix, "weights")) == pytest.approx(list(get(new, "weights")), rel=1e-12)
    assert list(get(mix, "sha256")) == list(get(new, "sha256"))
    # reopened: the sliders start at the saved t
    status, again = client.get(f"/api/material?prim={LIB_MIX}")
    assert again["stored"]["t"] == pytest.approx(t, abs=1e-6)


def test_reinterpolate_refuses_a_material_that_is_no_interpolation(library_copy):
    from brdf_usd.errors import StageError
    from brdf_usd.usd.interpolate import reinterpolate_stage

    stage, _ = library_copy
    before = stage.with_name("shot.edits.usda").read_bytes()
    with pytest.raises(StageError, match="not an interpolated material"):
        reinterpolate_stage(stage, LIB_SATIN, 0.5)
    assert stage.with_name("shot.edits.usda").read_bytes() == before


def test_t_of_recovers_the_per_parameter_t_of_lerp_params():
    from brdf_usd.models.space import lerp_params
    from brdf_usd.usd.interpolate import t_of

    pa = {"diffuse": (0.2, 0.1, 0.05), "specular": (0.5, 0.5, 0.5), "roughness": 0.3}
    pb = {"diffuse": (0.05, 0.2, 0.3), "specular": (0.9, 0.6, 0.2), "roughness": 0.1}
    for t in ({"diffuse": 0.0, "specular": 1.0, "roughness": 0.5},
              {"diffuse": 0.37, "specular": 0.81, "roughness": 0.06}):
        got = t_of("ggx", pa, pb, lerp_params("ggx", pa, pb, t), default=0.5)
        assert got == pytest.approx(t, abs=1e-9)
    # a parameter A and B agree on has no t of its own: the stored mean
    same = {**pb, "roughness": pa["roughness"]}
    got = t_of("ggx", pa, same, lerp_params("ggx", pa, same, 0.2), default=0.42)
    assert got["roughness"] == 0.42 and got["specular"] == pytest.approx(0.2, abs=1e-9)
