"""Planned paths on the reference rig: collision-free by an independent MuJoCo check."""

import numpy as np
import pytest
from plan_helpers import dense, mujoco_min_distance

from robodress.errors import PlanningError
from robodress.planning import ObstacleSpheres, PlannerSettings, PlanStatus, plan_path
from robodress.planning.planner import make_checker

# A mannequin forearm held in front of the rig's chest (static spheres).
MANNEQUIN = ObstacleSpheres(
    np.array([[0.42, 0.25, 1.0], [0.42, 0.15, 1.0], [0.42, 0.05, 1.0], [0.42, -0.05, 1.0]]),
    np.full(4, 0.05),
)


def pick(queries, dim, kind):
    return next(q for q in queries if q["dim"] == dim and q["kind"] == kind)


@pytest.mark.parametrize(("dim", "kind"), [(6, "torso"), (6, "arm"), (12, "arm")])
def test_path_is_free_by_mujoco_and_starts_exactly(rig, queries, dim, kind):
    q = pick(queries, dim, kind)
    assert mujoco_min_distance(rig, dense(np.stack([q["q_start"], q["q_goal"]]))).min() < 0
    path = plan_path(
        rig, q["q_start"], q["q_goal"], joints=q["joints"], rng=np.random.default_rng(0)
    )
    assert np.array_equal(path.q[0], q["q_start"]) and np.array_equal(path.q[-1], q["q_goal"])
    held = np.setdiff1d(np.arange(rig.nq), q["joints"])
    assert (path.q[:, held] == q["q_start"][held]).all()
    assert mujoco_min_distance(rig, dense(path.q)).min() >= -1e-9


def blocked_by_mannequin(rig, rng):
    """A left-arm query whose straight line only the mannequin blocks."""
    free, _ = make_checker(rig, rig.home, np.arange(6))
    with_m, _ = make_checker(rig, rig.home, np.arange(6), MANNEQUIN)
    for _ in range(5000):
        ends = rng.uniform(free.lower, free.upper, size=(2, 6))
        if not with_m.is_valid(ends).all():
            continue
        line = dense(ends)
        if free.is_valid(line).all() and not with_m.is_valid(line).all():
            return free.full(ends)
    raise AssertionError("no query blocked by the mannequin")


def test_path_avoids_a_mannequin_arm(rig):
    q_start, q_goal = blocked_by_mannequin(rig, np.random.default_rng(3))
    line = dense(np.stack([q_start, q_goal]))
    assert mujoco_min_distance(rig, line, MANNEQUIN).min() < 0
    path = plan_path(
        rig, q_start, q_goal, joints=np.arange(6), obstacles=MANNEQUIN, rng=np.random.default_rng(0)
    )
    assert mujoco_min_distance(rig, dense(path.q), MANNEQUIN).min() >= -1e-9


def test_same_seed_same_path(rig, queries):
    q = pick(queries, 12, "torso")
    a = plan_path(rig, q["q_start"], q["q_goal"], rng=np.random.default_rng(7))
    b = plan_path(rig, q["q_start"], q["q_goal"], rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.q, b.q)
    assert a.nodes == b.nodes


def test_start_and_goal_in_collision(rig, queries):
    q = pick(queries, 6, "torso")
    inside = q["q_start"].copy()
    inside[:6] = [0.0, -0.25, 0.0, 2.4, 0.0, 0.0]  # left forearm folded into the torso
    checker, _ = make_checker(rig, inside, np.arange(6))
    assert not checker.valid(inside[:6])
    with pytest.raises(PlanningError) as err:
        plan_path(rig, inside, q["q_goal"], joints=np.arange(6), rng=np.random.default_rng(0))
    assert err.value.status == PlanStatus.START_INVALID
    with pytest.raises(PlanningError) as err:
        plan_path(rig, q["q_start"], inside, joints=np.arange(6), rng=np.random.default_rng(0))
    assert err.value.status == PlanStatus.GOAL_INVALID


def test_no_path_raises_timeout_with_nodes(rig):
    """Only the left elbow moves and a sphere sits in the hand's way: no path exists."""
    from robodress.model import MujocoKinematics

    q_start, q_goal = rig.home.copy(), rig.home.copy()
    q_start[3], q_goal[3] = 0.2, 2.0
    mid = rig.home.copy()
    mid[3] = 1.1
    hand = MujocoKinematics(rig).site_pose(mid, "l_clamp").p_world
    wall = ObstacleSpheres(hand[None], np.array([0.03]))
    with pytest.raises(PlanningError) as err:
        plan_path(
            rig,
            q_start,
            q_goal,
            joints=np.array([3]),
            obstacles=wall,
            rng=np.random.default_rng(0),
            settings=PlannerSettings(max_iterations=50),
        )
    assert err.value.status == PlanStatus.TIMEOUT
    assert err.value.nodes >= 2
    # A wall-clock budget with an injected clock stops it too.
    ticks = iter(np.arange(0.0, 1e3, 0.01))
    with pytest.raises(PlanningError) as err:
        plan_path(
            rig,
            q_start,
            q_goal,
            joints=np.array([3]),
            obstacles=wall,
            rng=np.random.default_rng(0),
            time_budget=0.05,
            clock=lambda: next(ticks),
        )
    assert err.value.status == PlanStatus.TIMEOUT


def test_bad_input(rig, queries):
    q = pick(queries, 6, "torso")
    goal = q["q_goal"].copy()
    goal[8] += 0.1  # a right-arm joint, not planned for
    with pytest.raises(PlanningError) as err:
        plan_path(rig, q["q_start"], goal, joints=np.arange(6), rng=np.random.default_rng(0))
    assert err.value.status == PlanStatus.INVALID_INPUT
    with pytest.raises(PlanningError):
        plan_path(rig, q["q_start"], q["q_goal"], joints=np.arange(6))  # no generator


def touching(checker, a, b, depth):
    """The point on a -> b where the clearance first reaches -depth (by bisection)."""
    line = dense(np.stack([a, b]))
    k = int(np.flatnonzero(checker.min_clearance(line) < 0)[0])
    lo, hi = line[k - 1], line[k]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if checker.min_clearance(mid[None])[0] > -depth:
            lo = mid
        else:
            hi = mid
    return lo


def test_start_overlapping_within_tolerance_leaves_without_going_deeper(rig, queries):
    q = pick(queries, 6, "torso")
    j = q["joints"]
    checker, _ = make_checker(rig, q["q_start"], j)
    start = q["q_start"].copy()
    start[j] = touching(checker, q["q_start"][j], q["q_goal"][j], 5e-5)
    depth = checker.min_clearance(start[j][None])[0]
    assert -1e-4 < depth < 0
    path = plan_path(rig, start, q["q_goal"], joints=j, rng=np.random.default_rng(0))
    assert np.array_equal(path.q[0], start)
    assert checker.min_clearance(dense(path.q[:, j], 0.001)).min() >= depth - 1e-12
    assert checker.is_valid(path.q[1:, j]).all()
    line = dense(np.stack([q["q_start"][j], q["q_goal"][j]]))
    deep = q["q_start"].copy()
    deep[j] = line[np.argmin(checker.min_clearance(line))]
    assert checker.min_clearance(deep[j][None])[0] < -1e-4
    with pytest.raises(PlanningError) as err:
        plan_path(rig, deep, q["q_goal"], joints=j, rng=np.random.default_rng(0))
    assert err.value.status == PlanStatus.START_INVALID


def about_1mm_into_contact(rig, queries):
    """(query, its joints, their checker, the first pose on its straight line 1 mm deep)."""
    q = pick(queries, 6, "torso")
    j = q["joints"]
    checker, _ = make_checker(rig, q["q_start"], j)
    line = dense(np.stack([q["q_start"][j], q["q_goal"][j]]), 1e-4)
    clear = checker.min_clearance(line)
    pose = q["q_start"].copy()
    pose[j] = line[int(np.flatnonzero(clear < -1e-3)[0])]
    return q, j, checker, pose


def test_actions_leave_a_start_the_safety_filters_braking_carried_into_contact(rig, queries):
    from robodress.actions.follow import PLANNER_SETTINGS

    q, j, checker, start = about_1mm_into_contact(rig, queries)
    depth = checker.min_clearance(start[j][None])[0]
    assert -2e-3 < depth < -1e-4  # beyond the IK keyframes' tolerance
    with pytest.raises(PlanningError):
        plan_path(rig, start, q["q_goal"], joints=j, rng=np.random.default_rng(0))
    path = plan_path(
        rig, start, q["q_goal"], joints=j, rng=np.random.default_rng(0), settings=PLANNER_SETTINGS
    )
    assert np.array_equal(path.q[0], start)
    assert checker.min_clearance(dense(path.q[:, j], 0.001)).min() >= depth - 1e-12
    assert checker.is_valid(path.q[1:, j]).all()


def test_actions_never_plan_to_a_goal_in_contact(rig, queries):
    from robodress.actions.follow import PLANNER_SETTINGS

    q, j, checker, goal = about_1mm_into_contact(rig, queries)
    assert -2e-3 < checker.min_clearance(goal[j][None])[0] < -1e-4
    # As a start it is left (the rig is there); as a goal it would be commanded and held.
    plan_path(rig, goal, q["q_goal"], joints=j, rng=np.random.default_rng(0),
              settings=PLANNER_SETTINGS)
    with pytest.raises(PlanningError) as err:
        plan_path(rig, q["q_start"], goal, joints=j, rng=np.random.default_rng(0),
                  settings=PLANNER_SETTINGS)
    assert err.value.status == PlanStatus.GOAL_INVALID


def test_zero_length_query(rig):
    from robodress.planning import time_parameterize
    from robodress.safety import JointLimits

    path = plan_path(rig, rig.home, rig.home, rng=np.random.default_rng(0))
    assert np.array_equal(path.q[0], rig.home) and np.array_equal(path.q[-1], rig.home)
    traj = time_parameterize(path, JointLimits.from_rig(rig), rig.control_dt)
    assert len(traj.q) == 1


def test_every_shipped_query_gives_a_free_timed_path(rig, queries):
    from robodress.planning import plan_trajectory
    from robodress.safety import JointLimits

    limits = JointLimits.from_rig(rig)
    for k, q in enumerate(queries):
        traj, path = plan_trajectory(
            rig, q["q_start"], q["q_goal"], limits, np.random.default_rng(k), joints=q["joints"]
        )
        assert np.array_equal(traj.q[0], q["q_start"])
        assert mujoco_min_distance(rig, dense(traj.q)).min() >= -1e-9, k


def test_held_joints_in_collision(rig):
    q = rig.home.copy()
    q[7:13] = [0.0, -0.25, 0.0, 2.4, 0.0, 0.0]  # right forearm folded into the torso
    goal = q.copy()
    goal[0] += 0.3
    with pytest.raises(PlanningError) as err:
        plan_path(rig, q, goal, joints=np.arange(6), rng=np.random.default_rng(0))
    assert err.value.status == PlanStatus.START_INVALID
    assert "held" in str(err.value)
