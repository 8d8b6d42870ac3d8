"""Small real assets for the USD and pipeline tests (shared by tests/usd and tests/pipeline).

Tables are synthetic measured-like MERL files with known parameters; the fitted asset is built
and fitted once per session, and each test gets its own copy (tables hard-linked: nothing in
the package modifies a source table, and tests that re-measure replace the file).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
GOLD = "/World/Looks/gold"
PLASTIC = "/World/Looks/red_plastic"
#: A re-measurement of the gold: other specular colour and roughness.
GOLD_B = {"diffuse": (0.0, 0.0, 0.0), "specular": (0.9, 0.7, 0.35), "roughness": 0.4,
          "coat": 0.0, "retro": False}


def make_tables(folder: Path) -> dict[str, Path]:
    from brdf_usd.measured.synthetic import synthetic_merl

    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for seed, name in enumerate(("gold", "red_plastic")):
        table, _ = synthetic_merl(seed=seed, preset=name)
        out[name] = table.save(folder / f"{name}.binary")
    table, _ = synthetic_merl(seed=7, **GOLD_B)
    out["gold_b"] = table.save(folder / "gold_b.binary")
    return out


def copy_asset(src: Path, dst: Path) -> Path:
    """A copy of an asset folder: layers copied, tables hard-linked; returns the stage."""

    def link_or_copy(a, b):
        if a.endswith((".binary", ".bsdf")):
            try:
                os.link(a, b)
                return b
            except OSError:
                pass
        return shutil.copy2(a, b)

    shutil.copytree(src, dst, copy_function=link_or_copy)
    return dst / "shot.usda"


def replace_table(stage: Path, name: str, new: Path) -> Path:
    """Re-measure: replace the asset's table ``name`` by the content of ``new`` (atomically)."""
    target = stage.parent / "asset" / "tables" / f"{name}.binary"
    tmp = target.with_suffix(".new")
    shutil.copyfile(new, tmp)
    os.replace(tmp, target)
    return target


def run_python(code: str, *, env: dict | None = None, cwd: Path | None = None,
               timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    """Run Python code in a fresh interpreter of this venv."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, cwd=cwd, timeout=timeout, **kw)


def usdbrdf(*args: str, **kw) -> subprocess.CompletedProcess:
    """``usdbrdf ARGS`` as a subprocess."""
    code = "import sys; from brdf_usd.cli import run; sys.argv[0] = 'usdbrdf'; run()"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=kw.pop("timeout", 120), **kw)


def tree(folder: Path) -> dict[str, tuple[int, int]]:
    """{relative path: (size, mtime_ns)} of every file below ``folder`` (but the publish lock,
    which records its holder's pid)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and not p.name.endswith(".usdbrdf.lock"):
            st = p.stat()
            out[str(p.relative_to(folder))] = (st.st_size, st.st_mtime_ns)
    return out


def loads(text: str):
    return json.loads(text)


_CACHE: dict[str, object] = {}


def session_tables(tmp_path_factory) -> dict[str, Path]:
    """The synthetic tables, made once per test session (shared by tests/usd and pipeline)."""
    if "tables" not in _CACHE:
        _CACHE["tables"] = make_tables(tmp_path_factory.mktemp("tables"))
    return _CACHE["tables"]


def session_fitted_asset(tmp_path_factory) -> Path:
    """The demo asset with gold and red_plastic, GGX-fitted once per test session."""
    if "fitted" not in _CACHE:
        from brdf_usd.usd import ops
        from brdf_usd.usd.build import build_demo_asset

        tables = session_tables(tmp_path_factory)
        folder = tmp_path_factory.mktemp("fitted")
        stage = build_demo_asset(folder, {"gold": tables["gold"],
                                          "red_plastic": tables["red_plastic"]})
        ops.fit_stage(stage, ["ggx"], "log")
        _CACHE["fitted"] = folder
    return _CACHE["fitted"]
