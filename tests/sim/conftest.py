"""Small twin scenes shared by the tests (coarse garments, short settles)."""

from __future__ import annotations

import pytest

from robodress.hal.sim import SceneParams, SimScene, build_scene

SMALL = {"n_vertices": 200, "settle_time": 1.0}


@pytest.fixture(scope="session")
def sleeve_scene(rig) -> SimScene:
    return build_scene(SceneParams(scene="sleeve", **SMALL), rig=rig)


@pytest.fixture(scope="session")
def assist_scene(rig) -> SimScene:
    return build_scene(SceneParams(scene="assist", **SMALL), rig=rig)
