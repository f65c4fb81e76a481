"""Unsafe starts and failed solves: the answer is still a safe pose, with the reason."""

from __future__ import annotations

import numpy as np
import pytest

import robodress.ik.solve as solve_module
from robodress.errors import IKError
from robodress.ik import IKRequest, NoSafePoseError
from robodress.ik.sqp import SQPOutcome

from .helpers import RIGHT_ARM, active_clearance, tick_box


def penetrating_pose(rig, kin, depth_lo: float, depth_hi: float):  # noqa: ANN001, ANN201
    """A pose whose right arm overlaps another sphere by depth_lo..depth_hi [m]."""
    rng = np.random.default_rng(7)
    while True:
        q = rig.random_configuration(rng)
        if -depth_hi < active_clearance(rig, kin, q) < -depth_lo:
            return q


@pytest.mark.parametrize("tick", [True, False])
def test_a_penetrating_q_n_yields_a_safe_pose(rig, kin, tick_solver, keyframe_solver, tick):
    q_n = penetrating_pose(rig, kin, 0.001, 0.004)
    target = kin.site_pose(q_n, "r_hand").p_world
    box = tick_box(rig, q_n) if tick else None
    solver = tick_solver if tick else keyframe_solver
    res = solver.solve(IKRequest(targets=target, q_n=q_n, box=box, direction=[0, 0, -1]))
    assert active_clearance(rig, kin, res.q) >= -1e-4
    assert res.min_clearance >= -1e-4
    if box is not None:
        assert box.contains(res.q, tol=1e-6)


def test_q_n_outside_the_joint_limits_yields_a_pose_inside(rig, kin, tick_solver):
    q_n = rig.home.copy()
    elbow = rig.joint_index("r_elbow")
    # Outside by less than one tick of its speed window: the box reaches into the range.
    q_n[elbow] = rig.q_min[elbow] - 0.5 * rig.v_max[elbow] * rig.control_dt
    target = kin.site_pose(rig.home, "r_hand").p_world
    box = tick_box(rig, q_n)
    res = tick_solver.solve(IKRequest(targets=target, q_n=q_n, box=box, direction=[1, 0, 0]))
    assert np.all(res.q >= rig.q_min - 1e-6) and np.all(res.q <= rig.q_max + 1e-6)
    assert box.contains(res.q, tol=1e-6)


def test_q_n_far_outside_the_joint_limits_is_refused_not_jumped_from(rig, kin, tick_solver):
    q_n = rig.home.copy()
    elbow = rig.joint_index("r_elbow")
    q_n[elbow] = rig.q_min[elbow] - 0.3  # the safety box only moves it toward its range
    box = tick_box(rig, q_n)
    assert box.upper[elbow] < rig.q_min[elbow] and box.lower[elbow] == q_n[elbow]
    target = kin.site_pose(rig.home, "r_hand").p_world
    with pytest.raises(IKError, match="box must be non-empty"):
        tick_solver.solve(IKRequest(targets=target, q_n=q_n, box=box, direction=[1, 0, 0]))


@pytest.fixture
def broken_optimizer(monkeypatch):  # noqa: ANN201
    """Make the optimiser report a pose 7 rad outside the bounds (as sqpmethod once did)."""

    def bad(lins, x0, lo, hi, settings, radius=None):  # noqa: ANN001, ANN202
        return SQPOutcome(np.asarray(x0) + 7.0, 1, "converged", 0.0, 0.0)

    monkeypatch.setattr(solve_module, "run_sqp", bad)


def test_a_rejected_answer_holds_a_safe_q_n(rig, kin, tick_solver, broken_optimizer):
    q_n = rig.home.copy()
    target = kin.site_pose(q_n, "r_hand").p_world + np.array([0.0, 0.0, 0.01])
    res = tick_solver.solve(
        IKRequest(targets=target, q_n=q_n, box=tick_box(rig, q_n), direction=[1, 0, 0])
    )
    assert res.status == "held"
    np.testing.assert_array_equal(res.q, q_n)
    assert "rejected" in res.reason and "joint limits" in res.reason
    assert not res.reached


def test_a_rejected_answer_from_an_unsafe_q_n_recovers_or_raises(
    rig, kin, tick_solver, monkeypatch
):
    """With the optimiser broken, the recovery solve (also broken) cannot help: a clear error."""

    def bad(lins, x0, lo, hi, settings, radius=None):  # noqa: ANN001, ANN202
        return SQPOutcome(np.asarray(x0) + 7.0, 1, "converged", 0.0, 0.0)

    monkeypatch.setattr(solve_module, "run_sqp", bad)
    q_n = penetrating_pose(rig, kin, 0.001, 0.004)
    target = kin.site_pose(q_n, "r_hand").p_world
    with pytest.raises(NoSafePoseError, match="q_n is unsafe"):
        tick_solver.solve(
            IKRequest(targets=target, q_n=q_n, box=tick_box(rig, q_n), direction=[1, 0, 0])
        )


def test_recovery_moves_an_unsafe_q_n_to_the_nearest_safe_pose(rig, kin, tick_solver, monkeypatch):
    """Only the first optimisation fails: the recovery solve finds a safe pose in the box."""
    real = solve_module.run_sqp
    calls = []

    def first_fails(lins, x0, lo, hi, settings, radius=None):  # noqa: ANN001, ANN202
        calls.append(1)
        if len(calls) == 1:
            return SQPOutcome(np.asarray(x0) + 7.0, 1, "converged", 0.0, 0.0)
        return real(lins, x0, lo, hi, settings, radius)

    monkeypatch.setattr(solve_module, "run_sqp", first_fails)
    q_n = penetrating_pose(rig, kin, 0.001, 0.004)
    box = tick_box(rig, q_n)
    target = kin.site_pose(q_n, "r_hand").p_world
    res = tick_solver.solve(IKRequest(targets=target, q_n=q_n, box=box, direction=[1, 0, 0]))
    assert res.status == "recovered"
    assert "q_n is unsafe" in res.reason
    assert active_clearance(rig, kin, res.q) >= -1e-4
    assert box.contains(res.q, tol=1e-6)
    held = np.setdiff1d(np.arange(rig.nq), RIGHT_ARM)
    np.testing.assert_allclose(res.q[held], np.clip(q_n, box.lower, box.upper)[held])
