"""``usdbrdf db convert``: a JSON material folder of an earlier usdbrdf, read once into the
library stage with its stored fits; the folder is never modified, bad input changes nothing."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from brdf_usd.files import sha256_file
from brdf_usd.usd.library import Library
from tests.library.conftest import MATERIALS

#: ``usdbrdf`` as a separate process.
USDBRDF = [sys.executable, "-c", "from brdf_usd.cli import run; run()"]


def usdbrdf(*args):
    return subprocess.run([*USDBRDF, *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def json_folder(folder, measured_dir, reference_fits, rename=None):
    """The folder ``usdbrdf db add DIR`` made before the library was a stage: the measured
    files copied into ``materials/`` and ``index.json`` (its documented layout) with their
    fits."""
    rename = rename or {}
    (folder / "materials").mkdir(parents=True)
    materials = {}
    for name, _, _ in MATERIALS:
        new = rename.get(name, name)
        rel = f"materials/{new}.binary"
        shutil.copy(measured_dir / f"{name}.binary", folder / rel)
        sha = sha256_file(folder / rel)
        fit = dict(reference_fits[name].to_dict(), measured_sha256=sha)
        materials[new] = {"file": rel, "sha256": sha, "format": "merl", "fits": {"ggx": fit}}
    (folder / "index.json").write_text(json.dumps({"version": 1, "materials": materials},
                                                  indent=2, sort_keys=True) + "\n")
    return folder


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_convert_keeps_the_stored_fits_and_never_touches_the_folder(measured_dir,
                                                                   reference_fits, tmp_path):
    old = json_folder(tmp_path / "old_db", measured_dir, reference_fits,
                      rename={"glossy": "glossy-paint"})
    before = _snapshot(old)
    out = tmp_path / "library.usda"
    r = usdbrdf("db", "convert", old, "-o", out, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["materials"] == {"glossy-paint": "glossy_paint",
                                                 "matte": "matte", "satin": "satin"}
    assert _snapshot(old) == before  # the folder as it was
    lib = Library.open(out)
    assert lib.names == ["glossy_paint", "matte", "satin"]
    assert lib.entry("glossy-paint") is lib.entry("glossy_paint")  # the old name, as a stem
    for old_name, name in (("glossy", "glossy_paint"), ("matte", "matte"), ("satin", "satin")):
        e = lib.entry(name)
        assert e.file == (old / "materials" / f"{e.file.name}").resolve()
        assert e.sha256 == sha256_file(e.file) == e.fit("ggx").sha256
        ref = reference_fits[old_name]
        for p, value in ref.params.items():  # the stored fit, not a new one (float32)
            np.testing.assert_allclose(np.float32(e.fit("ggx").params[p]), np.float32(value),
                                       rtol=1e-6, atol=1e-7)
        assert e.fit("ggx").error == pytest.approx(ref.errors["log"], rel=1e-6)
    # the converted library is the library: nearest, list, a build over the same files
    r = usdbrdf("db", "nearest", out, "--of", "glossy-paint", "--set", "roughness=0.11",
                "--k", "1")
    assert r.returncode == 0 and r.stdout.split()[0] == "glossy_paint", r.stderr
    from brdf_usd.library.build import build_library

    report = build_library([old / "materials"], out, workers=1, bar=False)
    assert report.fitted == [] and sorted(report.reused) == lib.names


def test_converting_into_a_library_that_has_the_file_keeps_its_name(measured_dir,
                                                                    reference_fits, tmp_path):
    from brdf_usd.library.build import add_files
    from brdf_usd.library.convert import convert_json

    old = json_folder(tmp_path / "old", measured_dir, reference_fits)
    out = tmp_path / "library.usda"
    add_files(out, [old / "materials" / "satin.binary"], names=["my_satin"], bar=False)
    names = convert_json(old, out)
    assert names == {"glossy": "glossy", "matte": "matte", "satin": "my_satin"}
    assert Library.open(out).names == ["glossy", "matte", "my_satin"]


def test_bad_folders_are_one_line_exit_2_and_nothing_is_written(measured_dir, reference_fits,
                                                                tmp_path):
    old = json_folder(tmp_path / "old", measured_dir, reference_fits)
    out = tmp_path / "library.usda"
    # a file changed since its fits: refused, the library not written
    changed = old / "materials" / "satin.binary"
    changed.write_bytes(changed.read_bytes()[:-8] + bytes(8))
    before = _snapshot(old)
    cases = [(("db", "convert", old, "-o", out), "'satin' no longer matches"),
             (("db", "convert", tmp_path, out), "no index.json"),
             (("db", "convert", old), "give the library"),
             (("db", "convert", old, "-o", tmp_path / "library.json"), "name it *.usda")]
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "index.json").write_text("{not json")
    cases.append((("db", "convert", tmp_path / "broken", out), "not a material database index"))
    for args, why in cases:
        r = usdbrdf(*args)
        assert r.returncode == 2 and why in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not out.exists() and _snapshot(old) == before
    (old / "materials" / "matte.binary").unlink()
    r = usdbrdf("db", "convert", old, out)
    assert r.returncode == 2 and "'matte'" in r.stderr and "missing" in r.stderr
    assert not out.exists()
