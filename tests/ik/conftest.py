"""Solvers shared by the IK tests (building one takes ~30 ms, the seed library a few ms)."""

from __future__ import annotations

import pytest

from robodress.ik import IKSolver, IKTerms
from robodress.model import MujocoKinematics, RigModel

from .helpers import RIGHT_ARM


@pytest.fixture(scope="session")
def kin(rig: RigModel) -> MujocoKinematics:
    return MujocoKinematics(rig)


@pytest.fixture(scope="session")
def tick_solver(rig: RigModel) -> IKSolver:
    """The alignment tick: right hand, right arm active, orientation term on."""
    terms = IKTerms(joint_weight=0.1, orientation_weight=1.0, max_obstacles=4)
    return IKSolver(rig, ["r_hand"], RIGHT_ARM, terms)


@pytest.fixture(scope="session")
def keyframe_solver(rig: RigModel) -> IKSolver:
    return IKSolver(rig, ["r_hand"], RIGHT_ARM)
