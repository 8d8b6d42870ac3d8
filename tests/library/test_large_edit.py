"""Large edits of a stage material through a USD library (method 4b), reproduced by publish;
a missing or changed library material stops publish with one line."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from brdf_usd.library.build import build_library
from brdf_usd.usd.library import Library
from tests.library.conftest import cli

SATIN = "/World/Looks/satin"


@pytest.fixture(scope="module")
def built(measured_dir, tmp_path_factory):
    """A library of the three materials, and the folder of its files."""
    folder = tmp_path_factory.mktemp("lib")
    lib_dir = folder / "measured"
    lib_dir.mkdir()
    for p in measured_dir.glob("*.binary"):
        os.link(p, lib_dir / p.name)
    out = folder / "library.usda"
    build_library([lib_dir], out, workers=1, bar=False)
    return out, lib_dir


@pytest.fixture
def stage(measured_dir, tmp_path):
    """A fitted stage whose one material is the satin."""
    from brdf_usd.usd.build import build_demo_asset
    from brdf_usd.usd.ops import fit_stage

    path = build_demo_asset(tmp_path / "shot", {"satin": measured_dir / "satin.binary"})
    fit_stage(path)
    return path


def _by_hand(table_paths, fits, taus, params, weights):
    """sum_i w_i edit(m_i, p_i, params) from the core's edit, averaged where measured."""
    from brdf_usd.edit import EditSession
    from brdf_usd.measured import load

    num = den = 0.0
    for path, f, tau, w in zip(table_paths, fits, taus, weights, strict=True):
        e = EditSession(load(path), "ggx", f, prepare=False, transfer="auto",
                        fit_error=tau).apply(params, 0.0)
        num = num + np.where(e.valid, w * np.nan_to_num(e.coefficients), 0.0)
        den = den + np.where(e.valid, w, 0.0)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)


def test_edit_near_another_material_goes_through_it_and_publish_reproduces_it(built, stage):
    from brdf_usd.measured import load
    from brdf_usd.models.space import distance
    from brdf_usd.usd import author as A
    from brdf_usd.usd.large_edit import read_choice
    from brdf_usd.usd.stage import get_material, open_stage

    library, lib_dir = built
    code, out, err = cli("edit", stage, "--material", SATIN, "--set", "roughness=0.12",
                         "--library", library, "--json")
    assert code == 0, err
    record = json.loads(out)
    lib = Library.open(library)
    held = open_stage(stage)  # the prims live with it
    mat = get_material(held, SATIN)
    base = A.read_fit(mat.prim, "ggx")
    edited = record["edited"]
    assert edited["roughness"] == pytest.approx(0.12, rel=1e-6)
    # glossy (roughness 0.1) is nearer than the satin's own fit: it and the original, by 1/d
    d_glossy = distance("ggx", edited, lib.entry("glossy").fit("ggx").params)
    d_own = distance("ggx", edited, base.params)
    assert d_glossy < d_own
    w = [(1 / d_glossy) / (1 / d_glossy + 1 / d_own)]
    choice = read_choice(mat.prim)
    assert choice.materials == ("glossy",) and choice.sha256 == (lib.entry("glossy").sha256,)
    assert choice.weights == pytest.approx(w, rel=1e-9)
    assert record["library"]["materials"][0]["name"] == "glossy"
    # stored in the edits layer, not in the asset's layers
    edits = A.edits_layer_path(open_stage(stage)).read_text()
    assert "brdf:edit:library:materials" in edits

    code, out, err = cli("publish", stage, "--json")
    assert code == 0, err
    held = open_stage(stage)
    table = get_material(held, SATIN).prim.GetAttribute("brdf:published:file").Get().resolvedPath
    got = load(table)
    want = _by_hand([lib_dir / "glossy.binary", mat.file],
                    [lib.entry("glossy").fit("ggx").params, base.params],
                    [lib.entry("glossy").fit("ggx").error, base.error],
                    {**base.params, "roughness": edited["roughness"]}, [w[0], 1 - w[0]])
    assert got.coefficients.shape == want.shape
    ok = got.valid
    np.testing.assert_allclose(got.coefficients[ok], want[ok], rtol=1e-6, atol=1e-9)
    alone = _by_hand([mat.file], [base.params], [base.error], {**base.params,
                     "roughness": edited["roughness"]}, [1.0])  # the satin edited alone
    assert not np.allclose(got.coefficients[ok], alone[ok], rtol=0.05)


def test_small_edit_stays_on_the_original(built, stage):
    from brdf_usd.usd.large_edit import read_choice
    from brdf_usd.usd.stage import get_material, open_stage

    library, _ = built
    code, out, err = cli("edit", stage, "--material", SATIN, "--set", "roughness=0.31",
                         "--library", library, "--json")
    assert code == 0, err
    assert json.loads(out)["library"] is None
    held = open_stage(stage)
    assert read_choice(get_material(held, SATIN).prim) is None


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_missing_or_changed_library_material_stops_publish_naming_it(built, stage, tmp_path):
    import shutil

    from tests.library.conftest import write_material

    _, lib_dir = built
    own = tmp_path / "own"
    shutil.copytree(lib_dir, own / "measured", copy_function=shutil.copy)
    lib = own / "library.usda"
    build_library([own / "measured"], lib, workers=1, bar=False)
    code, _, err = cli("edit", stage, "--material", SATIN, "--set", "roughness=0.12",
                       "--library", lib)
    assert code == 0, err
    write_material(own / "measured" / "glossy.binary", 3, 0.15, (0.9, 0.6, 0.2))
    code, _, err = cli("publish", stage)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "'glossy'" in err and "changed since its fit" in err, err
    assert not (stage.parent / "published").exists() or not any(
        (stage.parent / "published").glob("satin.*.binary"))
    # a rebuilt library without the material: the entry is missing
    (own / "measured" / "glossy.binary").unlink()
    build_library([own / "measured"], lib, workers=1, bar=False)
    code, _, err = cli("publish", stage)
    assert code == 2 and "library material 'glossy'" in err and "no longer has" in err, err
    # the library file gone
    lib.unlink()
    code, _, err = cli("publish", stage)
    assert code == 2 and "library" in err and len(err.strip().splitlines()) == 1, err
    # and an edit through a file that is not a library changes nothing
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\n")
    before = (stage.parent / "shot.edits.usda").read_text()
    code, _, err = cli("edit", stage, "--material", SATIN, "--set", "roughness=0.2",
                       "--library", bad)
    assert code == 2 and "not a material library" in err, err
    assert (stage.parent / "shot.edits.usda").read_text() == before


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_the_same_edit_without_the_library_publishes_the_original_alone(built, stage):
    from brdf_usd.usd import author as A
    from brdf_usd.usd.stage import get_material, open_stage

    library, _ = built
    args = ("edit", stage, "--material", SATIN, "--set", "roughness=0.12")
    assert cli(*args, "--library", library)[0] == 0
    assert cli("publish", stage)[0] == 0  # this process now remembers the library choice
    assert cli(*args)[0] == 0  # the same parameters, no library: the choice is cleared
    code, _, err = cli("publish", stage)
    assert code == 0, err
    held = open_stage(stage)
    mat = get_material(held, SATIN)
    base = A.read_fit(mat.prim, "ggx")
    from brdf_usd.measured import load

    got = load(mat.prim.GetAttribute("brdf:published:file").Get().resolvedPath)
    alone = _by_hand([mat.file], [base.params], [base.error],
                     {**base.params, "roughness": 0.12}, [1.0])
    np.testing.assert_allclose(got.coefficients[got.valid], alone[got.valid], rtol=1e-6,
                               atol=1e-9)
