"""``usdbrdf db add / list / nearest / edit`` on the one library stage: the library as the
LIBRARY argument or ``--library`` (one meaning), adds incremental by hash, nearest materials,
large edits through it, and bad input as one line, exit 2, nothing written."""

from __future__ import annotations

import json
import math
import shutil
import struct

import numpy as np
import pytest

from brdf_usd.errors import ParameterValueError
from brdf_usd.files import sha256_file
from brdf_usd.library.build import add_files
from brdf_usd.usd.library import Library, lock_path
from tests.library.conftest import MATERIALS, cli, write_material

NAMES = sorted(n for n, _, _ in MATERIALS)


@pytest.fixture(scope="module")
def added(measured_dir, tmp_path_factory):
    """A library made by ``db add`` of the three materials, beside a copy of their folder."""
    folder = tmp_path_factory.mktemp("add")
    src = folder / "measured"
    shutil.copytree(measured_dir, src)
    library = folder / "library.usda"
    code, out, err = cli("db", "add", library, *(src / f"{n}.binary" for n in NAMES),
                         "--json")
    assert code == 0, err
    assert json.loads(out)["added"] == NAMES
    return library, src


def test_added_materials_reference_their_files_with_the_in_process_fits(added,
                                                                       reference_fits):
    library, src = added
    lib = Library.open(library)
    assert lib.names == NAMES
    for name in NAMES:
        e = lib.entry(name)
        assert e.file == (src / f"{name}.binary").resolve()  # referenced where it lies
        assert e.asset == f"./measured/{name}.binary"
        assert e.sha256 == sha256_file(e.file) == e.fit("ggx").sha256
        for p, value in reference_fits[name].params.items():  # USD stores float32
            np.testing.assert_allclose(np.float32(e.fit("ggx").params[p]), np.float32(value),
                                       rtol=1e-5, atol=1e-7, err_msg=f"{name} {p}")
    assert not (library.parent / "materials").exists()  # nothing copied


def test_the_library_argument_and_library_option_mean_the_same(added):
    library, _ = added
    answers = []
    for args in (["db", "nearest", library], ["db", "nearest", "--library", library]):
        code, out, err = cli(*args, "--set", "roughness=0.6", "--of", "matte", "--json")
        assert code == 0, err
        answers.append(json.loads(out))
    assert answers[0] == answers[1] and answers[0]["library"] == str(library)
    assert answers[0]["nearest"][0]["name"] == "matte"
    lists = [cli("db", "list", *a, "--json")[1] for a in ([library], ["--library", library])]
    assert lists[0] == lists[1] and sorted(json.loads(lists[0])["materials"]) == NAMES
    code, _, err = cli("db", "nearest", library, "--library", library, "--set", "roughness=1")
    assert code == 2 and "once" in err and err.count("\n") == 1


def test_nearest_is_every_parameter_at_the_library_median_or_the_of_materials_fit(added):
    from brdf_usd.models.space import distance, median_params

    library, _ = added
    lib = Library.open(library)
    fits = {n: lib.entry(n).fit("ggx").params for n in NAMES}
    code, out, _ = cli("db", "nearest", library, "--set", "roughness=0.9", "--k", "3", "--json")
    query = {**median_params("ggx", fits.values()), "roughness": 0.9}
    want = sorted((distance("ggx", query, p), n) for n, p in fits.items())
    got = json.loads(out)["nearest"]
    assert [x["name"] for x in got] == [n for _, n in want]
    assert [x["distance"] for x in got] == pytest.approx([d for d, _ in want], rel=1e-9)
    # an edit of the satin: only roughness differs, so its distance is the log ratio's
    code, out, _ = cli("db", "nearest", library, "--set", "roughness=0.9", "--of", "satin",
                       "--k", "1", "--json")
    (near,) = json.loads(out)["nearest"]
    fitted = fits["satin"]["roughness"]
    assert near["name"] == "satin"
    assert near["distance"] == pytest.approx(math.log(0.9 / fitted) / math.log(100), rel=1e-6)
    code, _, err = cli("db", "nearest", library, "--set", "shine=1")
    assert code == 2 and "valid parameters" in err and err.count("\n") == 1


def test_db_edit_is_the_edit_of_the_nearest_material_and_k2_lies_between(added, tmp_path):
    from brdf_usd.edit import edit

    library, _ = added
    lib = Library.open(library)
    dest = tmp_path / "edited.binary"
    code, out, err = cli("db", "edit", library, "--set", "roughness=0.5", "-o", dest, "--json")
    assert code == 0, err
    (chosen,) = json.loads(out)["materials"]
    e = lib.entry(chosen["name"])
    want = edit(e.load(), e.fit("ggx").to_fit(), {"roughness": 0.5})
    assert dest.read_bytes() == bytes(want.to_bytes())
    two = tmp_path / "two.binary"
    code, out, err = cli("db", "edit", "--library", library, "--set", "roughness=0.4",
                         "--k", "2", "-o", two, "--json")
    assert code == 0, err
    (a, da), (b, db_) = ((m["name"], m["distance"]) for m in json.loads(out)["materials"])
    ea, eb = (edit(lib.entry(n).load(), lib.entry(n).fit("ggx").to_fit(),
                   {"roughness": 0.4}).samples for n in (a, b))
    from brdf_usd.measured import load

    got = load(two).samples
    both = np.isfinite(ea) & np.isfinite(eb)
    wa = (1 / da) / (1 / da + 1 / db_)
    np.testing.assert_allclose(got[both], wa * ea[both] + (1 - wa) * eb[both], rtol=1e-6,
                               atol=1e-9)


def test_bad_edits_are_one_line_exit_2_and_write_nothing(added, tmp_path):
    library, src = added
    text = library.read_text()
    bad = tmp_path / "bad.binary"
    code, _, err = cli("db", "edit", library, "--set", "shine=1", "-o", bad)
    assert code == 2 and "valid parameters" in err and err.count("\n") == 1
    assert not bad.exists()
    stored = src / "satin.binary"
    before = stored.read_bytes()
    for target in (stored, library):
        code, _, err = cli("db", "edit", library, "--set", "roughness=0.3", "-o", target)
        assert code == 2 and "is a file of the library" in err and err.count("\n") == 1
    assert stored.read_bytes() == before and library.read_text() == text
    code, _, err = cli("db", "edit", library, "--set", "roughness=0.3")
    assert code == 2 and "-o/--output" in err


def test_adding_again_reuses_fits_while_the_hash_matches_and_refits_when_it_changes(
        measured_dir, tmp_path):
    src = tmp_path / "glossy.binary"
    shutil.copy(measured_dir / "glossy.binary", src)
    library = tmp_path / "library.usda"
    names, report = add_files(library, [src], bar=False)
    assert names == ["glossy"] and report.fitted == ["glossy"]
    first = Library.open(library).entry("glossy").fit("ggx")
    text = library.read_text()
    names, report = add_files(library, [src], bar=False)  # same content: nothing fitted
    assert report.reused == ["glossy"] and not report.fitted and library.read_text() == text
    # another model: only that one is fitted, the ggx fit is kept
    add_files(library, [src], ["ashikhmin_shirley"], bar=False)
    e = Library.open(library).entry("glossy")
    assert sorted(e.fits) == ["ashikhmin_shirley", "ggx"] and e.fit("ggx") == first
    # re-measured: refitted against the new hash, every model it had
    write_material(src, 9, 0.45, (0.5, 0.5, 0.5))
    names, report = add_files(library, [src], bar=False)
    e = Library.open(library).entry("glossy")
    assert report.fitted == ["glossy"] and e.sha256 == sha256_file(src) != first.sha256
    assert {f.sha256 for f in e.fits.values()} == {e.sha256} and len(e.fits) == 2
    assert e.fit("ggx").params["roughness"] == pytest.approx(0.45, rel=0.05)


def test_names_a_file_stem_and_a_name_given_to_another_file(measured_dir, tmp_path):
    a = tmp_path / "gold-paint.binary"
    shutil.copy(measured_dir / "glossy.binary", a)
    library = tmp_path / "library.usda"
    code, out, err = cli("db", "add", library, a)
    assert code == 0 and out.startswith("gold_paint: ggx"), err
    assert Library.open(library).entry("gold-paint").name == "gold_paint"
    # an existing name given to another file: that material now is the other file
    code, _, err = cli("db", "add", library, measured_dir / "satin.binary", "--name",
                       "gold_paint")
    assert code == 0, err
    e = Library.open(library).entry("gold_paint")
    assert e.file == (measured_dir / "satin.binary").resolve()
    assert e.sha256 == sha256_file(measured_dir / "satin.binary") == e.fit("ggx").sha256
    text = library.read_text()
    for args, why in ((["--name", "gold-paint"], "USD prim"),
                      (["--name", "x", "--name", "y"], "2 times for 1 files"),
                      (["--name", "other"], "already library material 'gold_paint'")):
        code, _, err = cli("db", "add", library, measured_dir / "satin.binary", *args)
        assert code == 2 and why in err and err.count("\n") == 1, err
    assert library.read_text() == text


def test_bad_input_to_add_is_one_line_exit_2_and_leaves_the_library(added, measured_dir,
                                                                   tmp_path):
    library, _ = added
    copy = tmp_path / "library.usda"
    shutil.copy(library, copy)
    text = copy.read_text()
    (tmp_path / "notes.txt").write_text("not a measurement")
    trunc = tmp_path / "trunc.binary"
    trunc.write_bytes(struct.pack("<3i", 90, 90, 180) + bytes(100))  # sniffs as MERL
    for args, why in (([copy, measured_dir / "glossy.binary", trunc], "trunc.binary"),
                      ([copy, tmp_path / "notes.txt"], "notes.txt"),
                      ([copy, tmp_path / "absent.binary"], "absent.binary"),
                      ([copy, measured_dir / "glossy.binary", "--model", "phong"], "phong"),
                      ([tmp_path / "lib", measured_dir / "glossy.binary"], "give the library"),
                      ([copy], "FILES")):
        code, _, err = cli("db", "add", *args)
        assert code == 2 and why in err and err.count("\n") == 1, (args, err)
        assert "Traceback" not in err
    assert copy.read_text() == text and not (tmp_path / "lib").exists()
    not_lib = tmp_path / "shot.usda"
    not_lib.write_text('#usda 1.0\ndef Scope "World" {}\n')
    code, _, err = cli("db", "add", not_lib, measured_dir / "glossy.binary")
    assert code == 2 and "not a material library" in err
    assert not_lib.read_text() == '#usda 1.0\ndef Scope "World" {}\n'
    with pytest.raises(ParameterValueError, match="each file needs a name of its own"):
        add_files(copy, [measured_dir / "glossy.binary", measured_dir / "satin.binary"],
                  names=["a", "a"])


def test_db_commands_on_a_folder_or_a_missing_library_say_what_to_do(tmp_path):
    code, _, err = cli("db", "list", tmp_path / "none.usda")
    assert code == 2 and "no such library" in err and err.count("\n") == 1
    old = tmp_path / "old"
    old.mkdir()
    (old / "index.json").write_text('{"version": 1, "materials": {}}\n')
    for args in (["list", old], ["nearest", old, "--set", "roughness=0.2"],
                 ["add", old, tmp_path / "x.binary"]):
        code, _, err = cli("db", *args)
        assert code == 2 and f"db convert {old}" in err and err.count("\n") == 1, err
    assert not lock_path(old).exists()
