"""Constant arrays kept on disk (brdf_usd._array_cache): built once, mapped bit for bit by later
processes, and a corrupt or unwritable cache is a rebuild or a bypass with one warning, never a
different result."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from brdf_usd import _array_cache as ac

ROOT = Path(__file__).resolve().parent.parent

#: In a fresh process: the bin directions and weights against a fresh computation of them, and
#: whether they came from a file mapping.
BINS = textwrap.dedent("""
    import json, numpy as np
    from brdf_usd.measured import merl
    wi, wo = merl.bin_directions()
    w = merl.bin_weights()
    ref_wi, ref_wo = merl._bin_directions()
    print(json.dumps({
        "equal": bool(np.array_equal(wi, ref_wi) and np.array_equal(wo, ref_wo)
                      and np.array_equal(w, merl._bin_weights())),
        "mapped": [isinstance(a.base, np.memmap) for a in (wi, wo, w)],
        "types": sorted({type(a).__name__ for a in (wi, wo, w)}),
        "writeable": [a.flags.writeable for a in (wi, wo, w)],
    }))
""")


def _env(cache: Path | str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(cache)
    return env


def _python(code: str, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=ROOT, env=env)


def _cli(args: list[str], env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "from brdf_usd.cli import run; run()", *args],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)


def test_built_once_then_mapped_bit_for_bit(tmp_path):
    env = _env(tmp_path / "cache")
    first = _python(BINS, env)
    assert first.returncode == 0, first.stderr
    built = json.loads(first.stdout)
    assert built == {"equal": True, "mapped": [False] * 3, "types": ["ndarray"],
                     "writeable": [False] * 3}
    entries = sorted(p.name for p in (tmp_path / "cache" / "usdbrdf" / "arrays").glob("*/*"))
    assert entries == ["merl-bin-directions", "merl-bin-weights"]
    second = _python(BINS, env)
    assert second.returncode == 0, second.stderr
    # plain read-only ndarrays over the file, equal to the computation to the last bit
    assert json.loads(second.stdout) == {**built, "mapped": [True] * 3}
    assert first.stderr == second.stderr == ""


def test_numba_cache_dir_holds_them_beside_the_kernels(tmp_path):
    env = {**_env(tmp_path / "home-cache"), "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    assert _python(BINS, env).returncode == 0
    assert list((tmp_path / "numba" / "brdf_usd-arrays").glob("*/merl-bin-directions/0.npy"))
    assert not (tmp_path / "home-cache").exists()


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    from brdf_usd.measured.synthetic import synthetic_merl

    return synthetic_merl(seed=5, preset="gold")[0].save(
        tmp_path_factory.mktemp("ac") / "gold.binary")


def _fit(table, env):
    r = _cli(["fit", str(table), "--json"], env)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    out.pop("seconds", None)
    return out, [line for line in r.stderr.splitlines() if line.strip()]


def test_a_corrupt_entry_is_computed_again_with_one_warning(table, tmp_path):
    env = _env(tmp_path / "cache")
    first, said = _fit(table, env)
    assert said == []
    files = list((tmp_path / "cache").rglob("*.npy"))
    assert len(files) >= 4  # bins, weights, the sampling, the albedo rows and quadratures
    for k, f in enumerate(files):  # a disk filled mid-write, garbage, a truncated header
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2] if k % 3 == 0 else
                      os.urandom(200) if k % 3 == 1 else b"\x93NUMPY")
    again, said = _fit(table, env)
    assert again == first  # the same fit, to the last digit
    assert len(said) == 1 and said[0].startswith("usdbrdf: warning: array cache entry"), said
    third, said = _fit(table, env)  # rewritten: clean again
    assert third == first and said == []


def test_an_unwritable_cache_is_bypassed_with_one_warning(table, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")  # nothing can be made under it, not even by root
    first, said = _fit(table, _env(tmp_path / "cache"))
    again, said = _fit(table, _env(blocker))
    assert again == first
    assert len(said) == 1 and said[0].startswith("usdbrdf: warning: array cache"), said
    assert "not writable" in said[0]


def test_a_full_disk_leaves_no_half_entry_and_warns_once(table, tmp_path):
    import resource

    def small_files():  # writes past 4 MB fail (EFBIG), as on a full disk; Python ignores SIGXFSZ
        resource.setrlimit(resource.RLIMIT_FSIZE, (4 << 20, 4 << 20))

    first, _ = _fit(table, _env(tmp_path / "ok"))
    r = subprocess.run([sys.executable, "-c", "from brdf_usd.cli import run; run()", "fit",
                        str(table), "--json"], capture_output=True, text=True, timeout=300,
                       cwd=ROOT, env=_env(tmp_path / "full"), preexec_fn=small_files)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    got.pop("seconds", None)
    assert got == first
    said = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(said) == 1 and "could not be written" in said[0], said
    digest = next((tmp_path / "full" / "usdbrdf" / "arrays").iterdir())
    # only the entries that fitted under the limit, whole; no temporary folder left
    assert all(not p.name.startswith(".") for p in digest.iterdir())
    for entry in digest.iterdir():
        for f in entry.iterdir():
            np.load(f, mmap_mode="r")


@pytest.fixture
def cache_root(tmp_path, monkeypatch):
    digest = tmp_path / "arrays" / "current"
    monkeypatch.setattr(ac, "_roots", [digest])
    return digest


def test_in_process_names_and_read_only(cache_root):
    big = np.arange(300_000, dtype=np.float64)
    calls = []

    def build():
        calls.append(1)
        return big * 2.0, big > 5

    a, b = ac.constant("test-pair", build)
    assert ac.name_of(a) == "test-pair.0" and ac.name_of(b) == "test-pair.1"
    assert ac.name_of(big) is None
    assert not a.flags.writeable and not b.flags.writeable
    a1, _ = ac.constant("test-pair", build)  # while it is written (or after): not built again
    assert calls == [1] and np.array_equal(a1, a)
    ac.flush()
    assert sorted(p.name for p in (cache_root / "test-pair").iterdir()) == ["0.npy", "1.npy"]
    a2, b2 = ac.constant("test-pair", build)  # from the file now
    assert calls == [1]
    np.testing.assert_array_equal(a2, big * 2.0)
    np.testing.assert_array_equal(b2, big > 5)
    assert b2.dtype == np.bool_ and isinstance(a2.base, np.memmap)
    small, = ac.constant("test-small", lambda: (np.ones(8),))  # not worth a file
    assert not (cache_root / "test-small").exists() and small.sum() == 8
    with pytest.raises(ValueError):
        ac.constant("../escape", build)


def test_an_entry_being_written_is_served_from_memory(cache_root, monkeypatch):
    import threading

    gate = threading.Event()
    write = ac._write

    def slow_write(folder, arrays):  # a disk slower than the process
        gate.wait(60)
        write(folder, arrays)

    monkeypatch.setattr(ac, "_write", slow_write)
    calls = []

    def build():
        calls.append(1)
        return (np.arange(200_000, dtype=np.float64),)

    a, = ac.constant("slow", build)
    b, = ac.constant("slow", build)  # the write is pending: the same arrays, not built again
    assert b is a and calls == [1] and not (cache_root / "slow").exists()
    gate.set()
    ac.flush()
    assert sorted(p.name for p in cache_root.iterdir()) == ["slow"]  # whole, no temporary
    c, = ac.constant("slow", build)
    assert calls == [1] and isinstance(c.base, np.memmap) and np.array_equal(c, a)


def test_old_code_versions_and_least_used_entries_are_removed(cache_root, monkeypatch):
    base = cache_root.parent
    for k in range(5):  # five older versions of the code, oldest first
        old = base / f"old{k}"
        old.mkdir(parents=True)
        os.utime(old, (time.time() - 1000 + k, time.time() - 1000 + k))
    payload = np.zeros(200_000)  # 1.6 MB an entry

    def constant(name, value):
        ac.constant(name, lambda: (payload + value,))
        ac.flush()

    constant("first", 1)
    kept = sorted(p.name for p in base.iterdir())
    assert kept == ["current", "old3", "old4"]  # KEEP = 3 digest folders
    monkeypatch.setattr(ac, "MAX_BYTES", 4_000_000)
    constant("second", 2)
    time.sleep(0.01)
    constant("first", 1)  # used again: the second is now the oldest
    constant("third", 3)
    assert sorted(p.name for p in cache_root.iterdir()) == ["first", "third"]


def test_only_the_package_s_own_angle_sets_are_kept(cache_root):
    from brdf_usd import physics

    physics._quadrature.cache_clear()
    try:
        # an RGL file's incident slices, a caller's angles: computed, read-only, not kept
        _, wo, _ = physics.hemisphere_quadrature(np.radians([7.0, 33.3, 61.0]))
        assert not wo.flags.writeable and ac.name_of(wo) is None
        # the albedo rows of the dense angles a fit's plausibility check found too bright
        from brdf_usd.fit.energy import _Rows

        rows = _Rows(physics.DENSE_THETA_I[3::4], None)
        assert not rows.w.flags.writeable and ac.name_of(rows.w) is None
        ac.flush()
        assert not cache_root.exists() or not any(cache_root.iterdir())
        _, wo, w = physics.hemisphere_quadrature(physics.DENSE_THETA_I)
        assert ac.name_of(wo) is not None
        ac.flush()
        assert [p.name.split("@")[0] for p in cache_root.iterdir()] == ["quadrature"]
        np.testing.assert_allclose(w.sum(axis=1), np.pi, rtol=1e-12)
    finally:
        physics._quadrature.cache_clear()
