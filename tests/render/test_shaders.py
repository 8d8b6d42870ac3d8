"""The #include resolver of the shared GLSL sources (no OpenGL needed)."""

from __future__ import annotations

import pytest

from brdf_usd.errors import RenderError
from brdf_usd.render import shaders


def test_includes_pasted_once_and_defines_after_version():
    src = shaders.resolve("sphere.frag", {"N_PARAMS": 5, "MAX_LIGHTS": 16, "SHADE_EDITED": None},
                          {"MODEL_SOURCE": "ggx.glsl"})
    lines = src.splitlines()
    assert lines[0] == "#version 330"
    assert lines[1:4] == ["#define N_PARAMS 5", "#define MAX_LIGHTS 16", "#define SHADE_EDITED"]
    assert "#include" not in src
    # common.glsl is included by edit.glsl and merl.glsl's users: pasted exactly once.
    assert src.count("const float PI =") == 1
    assert src.count("vec3 analytic_rho(") == 1 and "ggx_g1" in src
    assert "merl_lookup" in src


def test_model_alias_selects_the_model_file():
    src = shaders.resolve("probe.frag", {"N_PARAMS": 5, "SHADE_ANALYTIC": None},
                          {"MODEL_SOURCE": "abc.glsl"})
    assert "fresnel_dielectric" in src and "ggx_g1" not in src


def test_unknown_source_lists_the_valid_ones():
    with pytest.raises(RenderError, match=r"'nope.glsl' not found; valid sources: .*'ggx.glsl'"):
        shaders.resolve("nope.glsl")


def test_missing_alias_is_named():
    with pytest.raises(RenderError, match="MODEL_SOURCE"):
        shaders.resolve("probe.frag", {}, {})


def test_every_variant_compiles(gl):
    """Each model x shade x lookup compiles and links (no GL error)."""
    from brdf_usd.render.previews import GLSL_PARAMS, MAX_LIGHTS, N_PARAMS

    for model in GLSL_PARAMS:
        for defines in ({"SHADE_ANALYTIC": None}, {"SHADE_MEASURED": None},
                        {"SHADE_EDITED": None, "MERL_NEAREST": None},
                        {"SHADE_EDITED": None, "MERL_HW_FILTER": None}):
            d = {"N_PARAMS": N_PARAMS, "MAX_LIGHTS": MAX_LIGHTS, **defines}
            for frag in ("sphere.frag", "probe.frag"):
                prog = shaders.program(gl, "fullscreen.vert", frag, d,
                                       {"MODEL_SOURCE": f"{model}.glsl"})
                assert prog is shaders.program(gl, "fullscreen.vert", frag, d,
                                               {"MODEL_SOURCE": f"{model}.glsl"})
