"""Property tests of the IK's guarantees: bounds, speed, spheres, accuracy, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robodress.errors import IKError
from robodress.ik import IKRequest, IKSolver
from robodress.model import MujocoKinematics, RigModel

from .helpers import RIGHT_ARM, active_clearance, free_pose, tick_box

PROPERTY = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
seeds = st.integers(min_value=0, max_value=2**31 - 1)


def assert_safe(rig: RigModel, kin: MujocoKinematics, q: np.ndarray, q_n: np.ndarray, box) -> None:  # noqa: ANN001
    assert np.isfinite(q).all()
    assert np.all(q >= rig.q_min - 1e-6) and np.all(q <= rig.q_max + 1e-6)
    q_c = np.clip(q_n, rig.q_min, rig.q_max)
    if box is not None:
        assert np.all(q >= box.lower - 1e-6) and np.all(q <= box.upper + 1e-6)
        assert np.all(np.abs(q - q_c) <= rig.v_max * rig.control_dt + 1e-6)
    held = np.setdiff1d(np.arange(rig.nq), RIGHT_ARM)
    lo = rig.q_min if box is None else box.lower
    hi = rig.q_max if box is None else box.upper
    np.testing.assert_allclose(q[held], np.clip(q_n, lo, hi)[held], atol=1e-12)
    assert active_clearance(rig, kin, q) >= -1e-4


@PROPERTY
@given(seed=seeds, far=st.booleans())
def test_tick_never_violates_and_reaches_reachable_targets(rig, kin, tick_solver, seed, far):
    rng = np.random.default_rng(seed)
    q_n = free_pose(rig, kin, rng)
    box = tick_box(rig, q_n)
    reachable = False
    if far:  # anywhere in the workspace: usually not reachable this tick
        target = kin.site_pose(free_pose(rig, kin, rng), "r_hand").p_world
    else:  # a pose inside the window: reachable
        q_true = q_n.copy()
        q_true[RIGHT_ARM] = rng.uniform(box.lower[RIGHT_ARM], box.upper[RIGHT_ARM])
        target = kin.site_pose(q_true, "r_hand").p_world
        reachable = active_clearance(rig, kin, q_true) > 0.0
    d = rng.normal(size=3)
    res = tick_solver.solve(IKRequest(targets=target, q_n=q_n, box=box, direction=d))
    assert_safe(rig, kin, res.q, q_n, box)
    error = np.linalg.norm(kin.site_pose(res.q, "r_hand").p_world - target)
    assert res.residual == pytest.approx(error, abs=1e-9)
    assert res.reached == (error <= 1e-4)
    if reachable:
        assert res.reached, res.reason


@PROPERTY
@given(seed=seeds)
def test_keyframe_reaches_far_targets_within_limits(rig, kin, keyframe_solver, seed):
    rng = np.random.default_rng(seed)
    q_n = free_pose(rig, kin, rng)
    q_true = q_n.copy()
    q_true[RIGHT_ARM] = free_pose(rig, kin, rng)[RIGHT_ARM]
    if active_clearance(rig, kin, q_true) < 0.005:
        return
    target = kin.site_pose(q_true, "r_hand").p_world
    res = keyframe_solver.solve(IKRequest(targets=target, q_n=q_n))
    assert_safe(rig, kin, res.q, q_n, None)
    assert res.reached, res.reason
    assert np.linalg.norm(kin.site_pose(res.q, "r_hand").p_world - target) <= 1e-4


def test_target_inside_the_torso_is_not_reached_and_nothing_penetrates(rig, kin, keyframe_solver):
    q_n = rig.home.copy()
    target = np.array([0.0, -0.05, 1.03])  # the torso's lower sphere row
    res = keyframe_solver.solve(IKRequest(targets=target, q_n=q_n))
    assert not res.reached
    assert res.residual > 0.05
    assert "not reached" in res.reason
    assert_safe(rig, kin, res.q, q_n, None)
    # The hand got as close as the spheres allow: much closer than from home.
    start = np.linalg.norm(kin.site_pose(q_n, "r_hand").p_world - target)
    assert res.residual < 0.5 * start


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_target_is_rejected(rig, tick_solver, bad):
    target = np.array([0.2, -0.3, bad])
    with pytest.raises(IKError, match="target of effector 'r_hand' is not finite"):
        tick_solver.solve(
            IKRequest(
                targets=target, q_n=rig.home, box=tick_box(rig, rig.home), direction=[0, 0, 1]
            )
        )


def test_bad_requests_name_the_field(rig, tick_solver):
    box = tick_box(rig, rig.home)
    p = np.array([0.2, -0.3, 1.0])
    with pytest.raises(IKError, match="direction"):
        tick_solver.solve(IKRequest(targets=p, q_n=rig.home, box=box))
    with pytest.raises(IKError, match="q_n must have shape"):
        tick_solver.solve(IKRequest(targets=p, q_n=rig.home[:6], box=box, direction=[1, 0, 0]))
    far_box = tick_box(rig, rig.home + 0.3)
    with pytest.raises(IKError, match="speed window around q_n"):
        tick_solver.solve(IKRequest(targets=p, q_n=rig.home, box=far_box, direction=[1, 0, 0]))
    with pytest.raises(IKError, match="max_obstacles=4"):
        tick_solver.solve(
            IKRequest(
                targets=p, q_n=rig.home, box=box, direction=[1, 0, 0], obstacles=np.zeros((5, 4))
            )
        )


def test_unknown_effector_lists_the_choices(rig):
    with pytest.raises(KeyError, match="r_hand"):
        IKSolver(rig, ["r_foot"])
    with pytest.raises(IKError, match="moved by none of the active joints"):
        IKSolver(rig, ["r_hand"], active_joints=[0, 1])
