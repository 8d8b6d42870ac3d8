"""Library materials are found by name or by their file's stem (names are made from stems)."""

from __future__ import annotations

import os

import pytest

from brdf_usd.errors import DatabaseError
from brdf_usd.library.build import build_library
from brdf_usd.usd.library import Library
from tests.usd.assets import ROOT, usdbrdf


@pytest.fixture(scope="module")
def library(measured_dir, tmp_path_factory):
    """Two folders, each with a ``gold-paint.binary`` (other content), and ``matte``."""
    root = tmp_path_factory.mktemp("stems")
    for folder, src in (("a", "glossy"), ("b", "satin")):
        (root / folder).mkdir()
        os.link(measured_dir / f"{src}.binary", root / folder / "gold-paint.binary")
    os.link(measured_dir / "matte.binary", root / "a" / "matte-paint.binary")
    out = root / "library.usda"
    build_library([root / "a", root / "b"], out, ["ggx"], workers=1, bar=False)
    return out


def test_a_file_stem_finds_its_material(library):
    lib = Library.open(library)
    assert "matte_paint" in lib.names and "matte-paint" not in lib.names
    assert lib.entry("matte-paint") is lib.entry("matte_paint")
    r = usdbrdf("db", "nearest", "--library", str(library), "--of", "matte-paint",
                "--set", "roughness=0.6", "--k", "1", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[0] == "matte_paint"


def test_a_stem_of_several_files_and_an_unknown_name_are_refused_listing_names(library):
    names = Library.open(library).names
    gold = [n for n in names if n.startswith("gold_paint")]
    assert len(gold) == 2
    with pytest.raises(DatabaseError, match="file stem of several materials") as exc:
        Library.open(library).entry("gold-paint")
    assert all(repr(n) in str(exc.value) for n in gold)
    r = usdbrdf("db", "nearest", "--library", str(library), "--of", "silver-paint",
                "--set", "roughness=0.3", cwd=ROOT)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "by name or file stem" in r.stderr and "'matte_paint'" in r.stderr
