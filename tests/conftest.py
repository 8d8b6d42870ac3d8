"""Shared fixtures: real data under ../shared/data (skipped when absent) and small built data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("BRDF_USD_SHARED", ROOT.parent / "shared"))
DATA = SHARED / "data"


def need(path: Path) -> Path:
    """Skip the calling test, with a reason, when real data is absent."""
    if not path.exists():
        pytest.skip(f"real data not available: {path} is absent")
    return path


@pytest.fixture(scope="session")
def shared_data() -> Path:
    return need(DATA)


@pytest.fixture(scope="session")
def vectors() -> Path:
    return need(DATA / "vectors")


@pytest.fixture(scope="session")
def rgl_dir() -> Path:
    return need(DATA / "rgl")


@pytest.fixture(scope="session")
def nbrdf_tool() -> Path:
    need(DATA / "nbrdf" / "merl_nbrdf.npz")
    return need(SHARED / "tools" / "nbrdf_to_merl.py")


@pytest.fixture(scope="session")
def merl_from_nbrdf(nbrdf_tool, tmp_path_factory):
    """Factory: path of a genuine MERL table rebuilt from the neural fit of a MERL material."""
    import subprocess
    import sys

    folder = tmp_path_factory.mktemp("merl")
    cache: dict[str, Path] = {}

    def build(name: str) -> Path:
        if name not in cache:
            out = folder / f"{name}.binary"
            subprocess.run([sys.executable, str(nbrdf_tool), name, str(out)], check=True)
            cache[name] = out
        return cache[name]

    return build


# -- USD assets shared by tests/usd and tests/pipeline (built once per session) --------------


@pytest.fixture(scope="session")
def tables(tmp_path_factory):
    from tests.usd.assets import session_tables

    return session_tables(tmp_path_factory)


@pytest.fixture(scope="session")
def fitted_asset(tmp_path_factory):
    """Folder of an asset (shot.usda -> looks.usda by reference, geo.usda by payload) with
    GGX fits of its two measured materials."""
    from tests.usd.assets import session_fitted_asset

    return session_fitted_asset(tmp_path_factory)


@pytest.fixture
def asset(fitted_asset, tmp_path):
    """This test's own copy of the fitted asset; returns its stage path."""
    from tests.usd.assets import copy_asset

    return copy_asset(fitted_asset, tmp_path / "asset_copy")
