"""The memory budget (docs/security.md): every command on every input stays under 1.5 GB of
peak RSS. Grids beyond the bounds are refused from their declared shapes, before anything is
read; a sparse file is never materialised; at the bounds, the heaviest commands fit.

Peak RSS is measured in a wrapper process (``resource.getrusage(RUSAGE_CHILDREN)`` sees only
the command), which also kills the command past a hard ceiling, so that a regression fails
fast instead of exhausting the machine."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

#: The budget of docs/security.md, and the ceiling at which the wrapper kills a command.
BUDGET_MB = 1536
CEILING_MB = 2500

_WRAPPER = r"""
import json, os, resource, subprocess, sys, threading, time
ceiling = int(sys.argv[1]) * 1024
cmd = [sys.executable, "-c",
       "import sys; from brdf_usd.cli import run; sys.argv[0] = 'usdbrdf'; run()", *sys.argv[2:]]
p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
killed = []
def watch():
    while p.poll() is None:
        try:
            with open(f"/proc/{p.pid}/status") as f:
                rss = next(int(l.split()[1]) for l in f if l.startswith("VmRSS:"))
        except (OSError, StopIteration):
            rss = 0
        if rss > ceiling:
            killed.append(rss)
            p.kill()
        time.sleep(0.05)
threading.Thread(target=watch, daemon=True).start()
out, err = p.communicate()
peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss // 1024
print(json.dumps({"rc": p.returncode, "peak_mb": peak, "killed": bool(killed),
                  "stdout": out, "stderr": err}))
"""


def measure(*args, timeout: float = 240) -> dict:
    """Run ``usdbrdf ARGS``; its exit code, output and peak RSS in MB."""
    proc = subprocess.run([sys.executable, "-c", _WRAPPER, str(CEILING_MB), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _one_line(r: dict) -> str:
    lines = r["stderr"].strip().splitlines()
    assert r["rc"] == 2 and len(lines) == 1 and "Traceback" not in r["stderr"], r
    return lines[0]


@pytest.fixture(scope="module")
def small_rgl(tmp_path_factory):
    """The fields of a small valid RGL file (a synthetic MERL resampled)."""
    from brdf_usd.measured.rgl.tensor import field_array
    from brdf_usd.measured.rgl.writer import resample
    from brdf_usd.measured.synthetic import synthetic_merl

    rgl = resample(synthetic_merl(seed=5, preset="gold")[0])
    data = rgl.to_bytes()
    return {name: field_array(data, f).copy() for name, f in rgl._fields.items()}


def grid_file(fields: dict, path, res: int, n_t: int = 2, vres: int | None = None, seed=0):
    """An RGL file with ``n_t`` incident angles of ``res`` x ``res`` samples (positive random
    values, every sample valid) and, optionally, a VNDF of ``vres`` x ``vres``."""
    from brdf_usd.measured.rgl.tensor import tensor_file

    rng = np.random.default_rng(seed)
    pick = np.linspace(0, len(fields["theta_i"]) - 1, n_t).round().astype(int)
    vndf = fields["vndf"][:, pick]
    if vres:
        vndf = np.repeat(np.repeat(vndf, -(-vres // vndf.shape[2]), 2),
                         -(-vres // vndf.shape[3]), 3)[:, :, :vres, :vres]
    rgb = (rng.random((1, n_t, 3, res, res)) * 0.5 + 0.1).astype(np.float32)
    out = {**fields, "theta_i": fields["theta_i"][pick], "vndf": np.ascontiguousarray(vndf),
           "rgb": rgb, "luminance": rgb.mean(axis=2).astype(np.float32),
           "valid": np.full((n_t * res * res + 7) // 8, 255, np.uint8)}
    path.write_bytes(tensor_file(out))
    return path


def _args(command: str, src, tmp_path) -> list:
    return {"inspect": ["inspect", src], "validate": ["validate", src],
            "fit": ["fit", src, "-o", tmp_path / "fit.json"],
            "edit": ["edit", src, "--set", "roughness=0.1", "-o", tmp_path / "e.bsdf"],
            "convert": ["convert", src, tmp_path / "c.binary"]}[command]


ALL = ["inspect", "validate", "fit", "edit", "convert"]


@pytest.mark.parametrize("command", ALL)
def test_a_large_grid_is_refused_naming_its_size_and_the_limit(small_rgl, tmp_path, command):
    from brdf_usd.measured.rgl.tensor import MAX_SAMPLES

    src = grid_file(small_rgl, tmp_path / "big.bsdf", 1024)  # 2 x 1024^2 samples, 33 MB
    r = measure(*_args(command, src, tmp_path))
    line = _one_line(r)
    assert "2097152 samples" in line and str(MAX_SAMPLES) in line and "big.bsdf" in line
    assert r["peak_mb"] < BUDGET_MB


def test_a_large_vndf_is_refused(small_rgl, tmp_path):
    src = grid_file(small_rgl, tmp_path / "vndf.bsdf", 16, vres=2048)
    line = _one_line(measure("inspect", src))
    assert "'vndf'" in line and "cells" in line


@pytest.mark.parametrize("command", ALL)
def test_a_sparse_file_is_not_materialised(small_rgl, tmp_path, command):
    from brdf_usd.measured.rgl.tensor import tensor_file

    src = tmp_path / "sparse.bsdf"
    declared = 806 << 20
    data = tensor_file({**small_rgl, "padding": np.zeros(1, np.uint8)})
    # the last field claims 806 MB; the file is that long, but sparse: a hole on disk
    from brdf_usd.measured.rgl.tensor import parse_fields

    pad = parse_fields(data)["padding"]
    head = bytearray(data[:pad.offset])
    at = head.rfind(b"padding") + len(b"padding") + 3 + 8  # name, ndim, dtype, offset
    head[at:at + 8] = int(declared).to_bytes(8, "little")
    with open(src, "wb") as f:
        f.write(head)
        f.truncate(pad.offset + declared)
    assert src.stat().st_blocks * 512 < 8 << 20  # sparse indeed
    r = measure(*_args(command, src, tmp_path))
    line = _one_line(r)
    assert "sparse.bsdf" in line and "bytes" in line
    assert r["peak_mb"] < 400  # nothing of the declared 806 MB was read


@pytest.mark.slow
@pytest.mark.parametrize("command", ALL)
def test_at_the_bounds_every_command_stays_within_the_budget(small_rgl, tmp_path, command):
    from brdf_usd.measured.rgl.tensor import MAX_SAMPLES

    res = int(np.sqrt(MAX_SAMPLES // 2))
    src = grid_file(small_rgl, tmp_path / "edge.bsdf", res)  # 2 x 256^2: exactly the bound
    r = measure(*_args(command, src, tmp_path), timeout=400)
    assert r["rc"] in (0, 1) and "Traceback" not in r["stderr"], r["stderr"][-2000:]
    assert not r["killed"] and r["peak_mb"] < BUDGET_MB, r["peak_mb"]
