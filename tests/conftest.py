"""Shared fixtures: the reference rig is loaded once per test session."""

from __future__ import annotations

import pytest

from robodress.model import RigModel, load_rig


@pytest.fixture(scope="session")
def rig() -> RigModel:
    return load_rig()
