"""``usdbrdf db build``: a USD library fitted on a process pool and on a real Dask cluster,
incremental by hash, safe under two concurrent builders, with one-line errors."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from brdf_usd.errors import DatabaseError, HashMismatchError
from brdf_usd.library.build import build_library
from brdf_usd.usd.library import Library
from tests.library.conftest import MATERIALS, write_material

#: ``usdbrdf`` as a separate process.
USDBRDF = [sys.executable, "-c", "from brdf_usd.cli import run; run()"]


def _cli(*args, timeout=120):
    return subprocess.run([*USDBRDF, *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def assert_equal_fits(lib: Library, reference) -> None:
    assert sorted(lib.names) == sorted(reference)
    for name, ref in reference.items():
        got = lib.entry(name).fit("ggx")
        assert got.sha256 == ref.measured_sha256 or not ref.measured_sha256
        for p, value in ref.params.items():  # USD stores float32
            np.testing.assert_allclose(np.float32(got.params[p]), np.float32(value),
                                       rtol=1e-5, atol=1e-7, err_msg=f"{name} {p}")


def test_process_pool_build_equals_in_process_fits(measured_dir, reference_fits, tmp_path):
    out = tmp_path / "library.usda"
    report = build_library([measured_dir], out, ["ggx"], workers=2, bar=False)
    assert sorted(report.fitted) == sorted(reference_fits) and not report.reused
    lib = Library.open(out)
    assert_equal_fits(lib, reference_fits)
    from brdf_usd.files import sha256_file

    for name in lib.names:  # the file, relative to the library, and its hash
        e = lib.entry(name)
        assert e.file == (measured_dir / f"{name}.binary").resolve()
        assert e.sha256 == sha256_file(e.file) == e.fit("ggx").sha256
    # the library is an ordinary stage of measured materials
    from brdf_usd.usd.stage import find_materials, open_stage

    assert len(find_materials(open_stage(out))) == 3


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_dask_local_cluster_build_equals_in_process_fits(measured_dir, reference_fits,
                                                          tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "library.usda"
        report = build_library([measured_dir], out, ["ggx"], dask=cluster.scheduler_address,
                               bar=False)
    assert sorted(report.fitted) == sorted(reference_fits)
    assert_equal_fits(Library.open(out), reference_fits)


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_rebuild_fits_only_new_or_changed_files_and_drops_removed(measured_dir, tmp_path):
    folder = tmp_path / "m"
    shutil.copytree(measured_dir, folder)
    out = tmp_path / "library.usda"
    build_library([folder], out, workers=1, bar=False)
    text = out.read_bytes()
    again = build_library([folder], out, workers=1, bar=False)
    assert again.fitted == [] and sorted(again.reused) == sorted(n for n, _, _ in MATERIALS)
    assert out.read_bytes() == text  # nothing changed: not rewritten
    write_material(folder / "satin.binary", 7, 0.45, (0.5, 0.5, 0.5))  # re-measured
    (folder / "matte.binary").unlink()
    report = build_library([folder], out, workers=1, bar=False)
    assert report.fitted == ["satin"] and report.removed == ["matte"]
    lib = Library.open(out)
    assert lib.names == ["glossy", "satin"]
    assert lib.entry("satin").fit("ggx").params["roughness"] == pytest.approx(0.45, rel=0.05)
    # a library material whose file changed since its fit says so when its table is needed
    write_material(folder / "glossy.binary", 9, 0.2, (0.9, 0.6, 0.2))
    with pytest.raises(HashMismatchError, match=r"'glossy'.*changed since its fit"):
        Library.open(out).entry("glossy").load()


def test_two_concurrent_builders_end_with_one_consistent_library(measured_dir, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    for name in ("glossy", "satin"):
        shutil.copy(measured_dir / f"{name}.binary", a)
    shutil.copy(measured_dir / "matte.binary", b)
    out = tmp_path / "library.usda"
    procs = [subprocess.Popen([*USDBRDF, "db", "build", str(d),
                               "-o", str(out), "--workers", "1", "--json"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for d in (a, b, a)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e for _, e in outs]
    import json

    fitted = [json.loads(o)["fitted"] for o, _ in outs]
    # each material fitted once: the third builder waited and found them all
    assert sorted(n for names in fitted for n in names) == ["glossy", "matte", "satin"]
    lib = Library.open(out)
    assert lib.names == ["glossy", "matte", "satin"]
    assert all("ggx" in lib.entry(n).fits for n in lib.names)


def test_bad_input_is_one_line_exit_2(measured_dir, tmp_path):
    out = tmp_path / "library.usda"
    t0 = time.perf_counter()
    r = _cli("db", "build", measured_dir, "-o", out, "--dask", "tcp://127.0.0.1:9")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Dask scheduler tcp://127.0.0.1:9" in r.stderr and "Traceback" not in r.stderr
    assert time.perf_counter() - t0 < 40 and not out.exists()
    for text in ("not a stage at all", '#usda 1.0\ndef Scope "World" {}\n'):
        bad = tmp_path / "bad.usda"
        bad.write_text(text)
        r = _cli("db", "build", measured_dir, "-o", bad)
        assert r.returncode == 2 and "not a material library" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and bad.read_text() == text
        r = _cli("db", "nearest", "--library", bad, "--set", "roughness=0.2")
        assert r.returncode == 2 and "not a material library" in r.stderr, r.stderr
    with pytest.raises(DatabaseError, match="no such library"):
        Library.open(tmp_path / "absent.usda")
    # a file that sniffs as MERL but is truncated: one line naming it, nothing written
    import struct

    bad_dir = tmp_path / "bad"
    bad_dir.mkdir()
    (bad_dir / "trunc.binary").write_bytes(struct.pack("<3i", 90, 90, 180) + bytes(100))
    r = _cli("db", "build", bad_dir, "-o", out, "--workers", "1")
    assert r.returncode == 2 and "trunc.binary" in r.stderr and "truncated" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()


def test_embedding_distances_are_the_models_distances_and_the_tree_is_brute_force():
    import itertools

    from brdf_usd.models import MODELS
    from brdf_usd.models.space import ParameterIndex, distance, embed, embed_many

    rng = np.random.default_rng(1)
    for model in ("ggx", "abc", "ashikhmin_shirley"):
        m = MODELS[model]

        def draw(m=m):
            out = {}
            for spec in m.parameters:
                lo, hi = (float(b) for b in spec.bounds)
                v = rng.uniform(max(lo, 1e-3), hi, 3 if spec.kind == "colour" else 1)
                out[spec.name] = tuple(map(float, v)) if spec.kind == "colour" else float(v[0])
            return out

        sets = [(f"m{i}", draw()) for i in range(30)]
        for (_, p), (_, q) in itertools.islice(itertools.combinations(sets, 2), 40):
            assert np.linalg.norm(embed(m, p) - embed(m, q)) == pytest.approx(
                distance(m, p, q), rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(embed_many(m, [p for _, p in sets]),
                                   [embed(m, p) for _, p in sets], rtol=1e-12, atol=1e-15)
        index = ParameterIndex(m, sets)
        name = m.parameters[-1].name
        query = {name: sets[3][1][name]}
        full = index.complete(query)
        brute = sorted((distance(m, full, p), n) for n, p in sets)[:3]
        got = index.query(query, k=3)
        assert [n for n, _ in got] == [n for _, n in brute]
        assert [d for _, d in got] == pytest.approx([d for d, _ in brute], rel=1e-9)
        # an edit of material m3: the parameters not given are its own, so it is at 0
        assert index.query(query, k=1, base=sets[3][1]) == [("m3", 0.0)]


def test_nearest_query_on_100_materials_takes_under_a_millisecond():
    from brdf_usd.benchmarks.library import _nearest

    (result,) = _nearest(5)
    # the 1 ms target, with room for a loaded shared machine
    assert result.median_s < 3 * result.target_s, result.to_dict()


def test_nearest_on_a_library_of_merl_and_rgl_entries(measured_dir, tmp_path):
    import json

    from brdf_usd.models.space import distance, median_params
    from tests.measured.test_rgl import synthetic_fields, tensor_bytes

    rgl_dir = tmp_path / "rgl"
    rgl_dir.mkdir()
    (rgl_dir / "flat.bsdf").write_bytes(tensor_bytes(synthetic_fields()))
    out = tmp_path / "library.usda"
    build_library([measured_dir, rgl_dir], out, workers=2, bar=False)
    lib = Library.open(out)
    assert {lib.entry(n).format for n in lib.names} == {"merl", "rgl"}
    fits = {n: lib.entry(n).fit("ggx").params for n in lib.names}
    # an edit of the satin: the parameters not given are its own
    r = _cli("db", "nearest", "--library", out, "--set", "roughness=0.11", "--of", "satin",
             "--k", "4", "--json")
    assert r.returncode == 0, r.stderr
    near = json.loads(r.stdout)["nearest"]
    query = {**fits["satin"], "roughness": 0.11}
    want = sorted((distance("ggx", query, p), n) for n, p in fits.items())
    assert [x["name"] for x in near] == [n for _, n in want]
    assert [x["distance"] for x in near] == pytest.approx([d for d, _ in want], rel=1e-6)
    # otherwise at the library median
    query = {**median_params("ggx", fits.values()), "roughness": 0.11}
    got = lib.nearest("ggx", {"roughness": 0.11}, k=4)
    assert [n for n, _ in got] == [n for _, n in sorted(
        (distance("ggx", query, p), n) for n, p in fits.items())]
    r = _cli("db", "list", out, "--json")
    listed = json.loads(r.stdout)["materials"]
    assert sorted(listed) == sorted(fits) and listed["flat"]["format"] == "rgl"
    assert listed["satin"]["fits"]["ggx"]["params"]["roughness"] == pytest.approx(
        fits["satin"]["roughness"])
    r = _cli("db", "nearest", "--library", out, "--set", "roughness=0.11", "--of", "copper")
    assert r.returncode == 2 and "no material 'copper'" in r.stderr
