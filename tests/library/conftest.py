"""Small measured folders for the library tests: tiny synthetic MERL tables with known fits."""

from __future__ import annotations

import io
from contextlib import redirect_stderr, redirect_stdout

import pytest

#: (name, roughness, specular) of the synthetic materials (GGX over a Burley diffuse, with 2%
#: noise: each measurement holds detail a GGX fit misses, its own residual). The diffuse takes
#: what the specular leaves, (1 - F0) of (0.2, 0.1, 0.05), so that every one is a plausible
#: measurement (albedo <= 1 at every angle): glossy's full diffuse reflected 1.12 at 85 degrees.
MATERIALS = [
    ("glossy", 0.1, (0.9, 0.6, 0.2)),
    ("satin", 0.3, (0.5, 0.5, 0.5)),
    ("matte", 0.6, (0.04, 0.04, 0.04)),
]


def cli(*args) -> tuple[int, str, str]:
    """``usdbrdf ARGS`` in this process: (exit code, stdout, stderr)."""
    from brdf_usd.cli import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def write_material(path, seed: int, roughness: float, specular) -> None:
    from brdf_usd.measured.synthetic import synthetic_merl

    diffuse = tuple(d * (1.0 - f) for d, f in zip((0.2, 0.1, 0.05), specular, strict=True))
    table, _ = synthetic_merl(seed, diffuse=diffuse, specular=specular,
                              roughness=roughness, noise=0.02, holes=0.0, retro=True)
    table.save(path)


@pytest.fixture(scope="session")
def measured_dir(tmp_path_factory):
    """A folder of three MERL files (plus a text file that is not one)."""
    folder = tmp_path_factory.mktemp("measured")
    for i, (name, r, s) in enumerate(MATERIALS):
        write_material(folder / f"{name}.binary", i, r, s)
    (folder / "notes.txt").write_text("not a measurement")
    return folder


@pytest.fixture(scope="session")
def reference_fits(measured_dir):
    """GGX fits made in this process, by material name."""
    from brdf_usd.fit import fit
    from brdf_usd.measured import load

    return {name: fit(load(measured_dir / f"{name}.binary"), model="ggx")
            for name, _, _ in MATERIALS}
