"""numba's kernel cache: a corrupt or unwritable cache is a miss with one warning, never an
error and never a different result (brdf_usd._kernel_cache); pxr and numba load lazily."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run(args, env=None, code=None, timeout=300, cwd=ROOT):
    cmd = [sys.executable, "-c", code] if code else [
        sys.executable, "-c", "from brdf_usd.cli import run; run()", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd,
                          env={**os.environ, **(env or {})})


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    from brdf_usd.measured.synthetic import synthetic_merl

    return synthetic_merl(seed=3, preset="gold")[0].save(
        tmp_path_factory.mktemp("kc") / "gold.binary")


def test_a_corrupt_kernel_cache_is_rebuilt_with_one_warning(table, tmp_path):
    # an edit runs numba kernels (a fit or a validate no longer loads numba at all)
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def edit(k):
        out = tmp_path / f"edited{k}.binary"
        r = run(["edit", str(table), "--set", "roughness=0.2", "-o", str(out), "--json"], env)
        assert r.returncode == 0, r.stderr
        return r, out.read_bytes()

    first, table1 = edit(1)
    entries = [p for p in (tmp_path / "cache").rglob("*") if p.suffix in (".nbi", ".nbc")]
    assert entries  # the kernels were cached there
    for p in entries:  # torn writes: garbage where the pickles were
        p.write_bytes(os.urandom(40))
    again, table2 = edit(2)
    def strip(text: str) -> str:  # the output's own name
        return text.replace("edited1", "X").replace("edited2", "X").replace("edited3", "X")

    assert strip(again.stdout) == strip(first.stdout)  # the same result, to the last digit
    assert table2 == table1
    warnings = [line for line in again.stderr.splitlines() if line.strip()]
    assert len(warnings) == 1 and warnings[0].startswith("usdbrdf: warning: kernel cache")
    assert "Traceback" not in again.stderr
    third, table3 = edit(3)  # rewritten: clean again
    assert third.stderr == "" and strip(third.stdout) == strip(first.stdout)
    assert table3 == table1


def test_no_writable_cache_location_compiles_in_memory_with_one_warning():
    # A kernel whose source file numba cannot place a cache beside (as in a read-only
    # install with a read-only home): numba raises at decoration; we compile in memory.
    code = textwrap.dedent("""
        import logging, sys
        logging.basicConfig(stream=sys.stderr, format="%(levelname)s %(message)s")
        import brdf_usd, numba
        src = "def twice(x):\\n    return 2 * x\\n"
        space = {}
        exec(compile(src, "/nonexistent/read-only/kernels.py", "exec"), space)
        k = numba.njit(cache=True)(space["twice"])
        print(k(21))
    """)
    r = run([], code=code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "42"
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "no writable kernel cache" in lines[0], r.stderr


def test_numba_without_brdf_usd_still_raises_there():
    # the independent side of the test above: plain numba refuses, so the fix is ours
    code = textwrap.dedent("""
        import numba
        space = {}
        exec(compile("def f(x):\\n    return x\\n", "/nonexistent/k.py", "exec"), space)
        numba.njit(cache=True)(space["f"])
    """)
    r = run([], code=code)
    assert r.returncode != 0 and "cannot cache function" in r.stderr


def test_import_and_help_load_neither_usd_nor_numba():
    code = ("import sys, brdf_usd.cli as c; sys.argv = ['usdbrdf', '--help']\n"
            "try:\n    c.run()\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('pxr', 'numba', 'scipy') if m in sys.modules))")
    r = run([], code=code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_schemas_register_when_usd_loads_after_brdf_usd():
    # brdf_usd first, pxr later: the schemas are there before the registry is built
    code = textwrap.dedent("""
        import sys, brdf_usd
        assert "pxr" not in sys.modules
        from pxr import Usd, UsdShade
        stage = Usd.Stage.CreateInMemory()
        prim = UsdShade.Material.Define(stage, "/M").GetPrim()
        print(prim.ApplyAPI("MeasuredBrdfAPI"), prim.HasAPI("MeasuredBrdfAPI"))
    """)
    r = run([], code=code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "True"]


def test_warm_says_whether_the_kernels_serve_other_cpus():
    # numba keys each cache entry on the CPU name and features: this machine's own by default
    # (an image warmed on one CPU model compiles again on every other), a fixed pair when both
    # variables are set (and NUMBA_CPU_NAME=generic fixes the features to none)
    code = "from brdf_usd.warm import kernel_target; print(*kernel_target())"
    clean = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CPU_")}
    cases = {"host": {}, "name only": {"NUMBA_CPU_NAME": "x86-64"},
             "v3": {"NUMBA_CPU_NAME": "x86-64-v3", "NUMBA_CPU_FEATURES": ""},
             "generic": {"NUMBA_CPU_NAME": "generic"}}
    got = {}
    for case, env in cases.items():
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=300, cwd=ROOT, env={**clean, **env})
        assert r.returncode == 0, r.stderr
        got[case] = r.stdout.split()
    import llvmlite.binding as ll

    assert got == {"host": [ll.get_host_cpu_name(), "False"], "name only": ["x86-64", "False"],
                   "v3": ["x86-64-v3", "True"], "generic": ["generic", "True"]}


@pytest.mark.slow
def test_after_warm_the_commands_compile_nothing(table, tmp_path):
    # usdbrdf warm in an empty cache, then the everyday commands in fresh processes: numba
    # writes no cache entry (NUMBA_DEBUG_CACHE prints one line per entry it saves)
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    r = run(["warm", "--json"], env, timeout=900)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["portable"] is ("NUMBA_CPU_NAME" in os.environ)  # unset: this CPU only
    arrays = Path(report["arrays_dir"])  # the constant arrays beside the kernels
    assert arrays.parent == tmp_path / "cache" / "brdf_usd-arrays"
    kept = sorted(p.name for p in arrays.iterdir())
    assert {"merl-bin-directions", "merl-bin-weights"} <= set(kept)
    assert len([k for k in kept if k.startswith("model-geometry-")]) == 3  # every model
    debug = {**env, "NUMBA_DEBUG_CACHE": "1"}
    for args in (["fit", str(table), "--json"],
                 ["edit", str(table), "--set", "roughness=0.2", "-o", str(tmp_path / "e.binary")],
                 ["edit", str(table), "--hue", "specular=40", "--transfer", "ratio",
                  "-o", str(tmp_path / "h.binary")],
                 ["validate", str(tmp_path / "e.binary")]):
        r = run(args, debug)
        assert r.returncode in (0, 1), r.stderr
        saved = [line for line in r.stdout.splitlines() if "data saved" in line]
        assert saved == [], f"{args[0]} compiled {saved}"
        assert sorted(p.name for p in arrays.iterdir()) == kept  # and computed no constant


@pytest.mark.slow
def test_a_change_in_an_inlined_module_recompiles_the_kernels_that_use_it(tmp_path):
    # numba keys an entry on its own file only: the lobe kernels inline the transfer formulas
    # of _transfer_kernels.py, and used to keep their old compiled code after a change there
    copy = tmp_path / "pkg"
    shutil.copytree(ROOT / "brdf_usd", copy / "brdf_usd",
                    ignore=shutil.ignore_patterns("__pycache__"))
    code = textwrap.dedent("""
        import numpy as np, brdf_usd
        from brdf_usd.edit import EditSession
        from brdf_usd.measured.synthetic import synthetic_merl
        m = synthetic_merl(seed=2, preset="gold")[0]
        fitp = {"diffuse": (0.0, 0.0, 0.0), "specular": (0.9, 0.6, 0.3), "roughness": 0.3}
        ed = EditSession(m, "ggx", fitp, transfer="ratio")
        assert brdf_usd.__file__.startswith(COPY), brdf_usd.__file__
        got = ed.coefficients({"roughness": 0.2})
        print(float(np.sum(np.where(m.valid & np.isfinite(got), got, 0.0))))
    """).replace("COPY", repr(str(copy)))
    env = {"PYTHONPATH": str(copy), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    before = run([], env, code=code, cwd=tmp_path)
    assert before.returncode == 0, before.stderr
    kernels = copy / "brdf_usd" / "edit" / "_transfer_kernels.py"
    text = kernels.read_text()
    assert "return c * ((e + eps) / (f + eps))" in text
    kernels.write_text(text.replace("return c * ((e + eps) / (f + eps))",
                                    "return 2.0 * c * ((e + eps) / (f + eps))"))
    after = run([], env, code=code, cwd=tmp_path)
    assert after.returncode == 0, after.stderr
    assert float(after.stdout) == pytest.approx(2.0 * float(before.stdout), rel=1e-9)
