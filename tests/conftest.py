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
