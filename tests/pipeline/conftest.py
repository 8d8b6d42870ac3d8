"""Fixtures for the pipeline tests: synthetic tables and a fitted asset, built once per session."""

from __future__ import annotations

import pytest

from tests.usd.assets import copy_asset, session_fitted_asset, session_tables


@pytest.fixture(scope="session")
def tables(tmp_path_factory):
    return session_tables(tmp_path_factory)


@pytest.fixture(scope="session")
def fitted_asset(tmp_path_factory):
    """Folder of an asset (shot.usda -> looks.usda by reference, geo.usda by payload) with
    GGX fits of its two measured materials."""
    return session_fitted_asset(tmp_path_factory)


@pytest.fixture
def asset(fitted_asset, tmp_path):
    """This test's own copy of the fitted asset; returns its stage path."""
    return copy_asset(fitted_asset, tmp_path / "asset_copy")
