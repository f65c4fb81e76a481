"""Timed trajectories respect speed and acceleration limits and pass the safety filter untouched."""

import numpy as np
import pytest

from robodress.errors import PlanningError
from robodress.planning import plan_path
from robodress.planning.planner import make_checker
from robodress.planning.timing import time_parameterize
from robodress.safety import CommandFilter, JointLimits


def replay(traj, limits, dt):
    """Feed the trajectory to the safety filter tick by tick; number of clipped ticks."""
    f = CommandFilter(limits, dt)
    f.reset(traj.q[0])
    clipped = sum(bool(f.apply(q).clipped.any()) for q in traj.q[1:])
    return clipped + bool(f.apply(traj.q[-1]).clipped.any())  # holding the goal afterwards


@pytest.fixture(scope="module")
def planned(rig, queries):
    out = []
    for kind, dim in (("torso", 12), ("arm", 12), ("arm", 6)):
        q = next(x for x in queries if x["dim"] == dim and x["kind"] == kind)
        out.append(
            (
                q,
                plan_path(
                    rig, q["q_start"], q["q_goal"], joints=q["joints"], rng=np.random.default_rng(1)
                ),
            )
        )
    return out


@pytest.mark.parametrize("speed_scale", [1.0, 0.4])
def test_limits_hold_and_filter_never_clips(rig, planned, speed_scale):
    limits = JointLimits.from_rig(rig).scaled(speed_scale)
    dt = rig.control_dt
    for q, path in planned:
        traj = time_parameterize(path, limits, dt)
        assert np.array_equal(traj.q[0], q["q_start"]) and np.array_equal(traj.q[-1], q["q_goal"])
        np.testing.assert_allclose(np.diff(traj.t), dt)
        vel = np.diff(traj.q, axis=0) / dt
        acc = np.diff(vel, axis=0) / dt
        assert (np.abs(vel) <= limits.v_max + 1e-9).all()
        assert (np.abs(acc) <= limits.a_max + 1e-9).all()
        assert np.abs(vel[0]).max() <= limits.a_max.max() * dt  # starts from rest
        assert np.abs(vel[-1]).max() <= limits.a_max.max() * dt  # stops at the goal
        assert replay(traj, limits, dt) == 0
        assert (traj.q >= limits.q_min).all() and (traj.q <= limits.q_max).all()


def test_samples_stay_on_a_free_path(rig, planned):
    limits = JointLimits.from_rig(rig)
    for q, path in planned:
        traj = time_parameterize(path, limits, rig.control_dt)
        _, motion = make_checker(rig, q["q_start"], q["joints"])
        assert motion.path_valid(traj.q[:, q["joints"]])  # also the chords between ticks


def test_slower_limits_take_longer(rig, planned):
    _, path = planned[0]
    fast = time_parameterize(path, JointLimits.from_rig(rig), rig.control_dt)
    slow = time_parameterize(path, JointLimits.from_rig(rig).scaled(0.5), rig.control_dt)
    assert slow.duration > 1.5 * fast.duration
    # No faster than the slowest joint's travel at full speed allows.
    travel = np.abs(np.diff(path.q, axis=0)).sum(axis=0)
    bound = (travel / JointLimits.from_rig(rig).v_max).max()
    assert bound <= fast.duration <= 1.6 * bound + 0.6  # speed-bound, plus ramps and corners


def test_single_point_and_bad_input(rig):
    limits = JointLimits.from_rig(rig)
    traj = time_parameterize(np.stack([rig.home, rig.home]), limits, rig.control_dt)
    assert len(traj.q) == 1 and np.array_equal(traj.q[0], rig.home)
    with pytest.raises(PlanningError):
        time_parameterize(np.full((3, rig.nq), np.nan), limits, rig.control_dt)
    with pytest.raises(PlanningError):
        time_parameterize(np.stack([rig.home, rig.home]), limits, 0.0)


def on_polyline(path_q):
    """Chord check that accepts only steps lying on the path (rejects every cut corner)."""

    def check(A, B):
        mids = 0.5 * (A + B)
        a, b = path_q[:-1], path_q[1:]
        d = b - a
        t = np.clip(np.einsum("mkj,kj->mk", mids[:, None] - a[None], d) / (d * d).sum(1), 0, 1)
        near = a[None] + t[..., None] * d[None]
        return np.linalg.norm(near - mids[:, None], axis=2).min(axis=1) < 1e-9

    return check


def test_chord_check_makes_the_motion_rest_on_vertices(rig, planned):
    limits = JointLimits.from_rig(rig)
    _, path = planned[1]
    free = time_parameterize(path, limits, rig.control_dt)
    check = on_polyline(path.q)
    assert not check(free.q[:-1], free.q[1:]).all()  # some steps cut corners
    exact = time_parameterize(path, limits, rig.control_dt, chord_check=check)
    assert check(exact.q[:-1], exact.q[1:]).all()
    assert replay(exact, limits, rig.control_dt) == 0
    assert exact.duration >= free.duration


def test_plan_trajectory_certifies_ticks(rig, queries):
    from robodress.planning import plan_trajectory

    q = next(x for x in queries if x["dim"] == 12 and x["kind"] == "torso")
    limits = JointLimits.from_rig(rig)
    traj, path = plan_trajectory(rig, q["q_start"], q["q_goal"], limits, np.random.default_rng(0))
    _, motion = make_checker(rig, q["q_start"], path.joints)
    assert np.array_equal(traj.q[0], q["q_start"])
    assert motion.path_valid(traj.q[:, path.joints])
    assert replay(traj, limits, rig.control_dt) == 0


def _touching_pose(rig, checker, joints):
    """(touching, free, deep): a pose overlapping by 10-90 um (within the endpoint tolerance)
    on the line from a free pose to one overlapping by more than 1 mm."""
    rng = np.random.default_rng(3)
    for _ in range(2000):
        free = rng.uniform(checker.lower, checker.upper)
        deep = rng.uniform(checker.lower, checker.upper)
        c_free, c_deep = checker.min_clearance(np.stack([free, deep]))
        if c_free > 0 and c_deep < -1e-3:
            a, b = free, deep
            for _ in range(60):
                m = 0.5 * (a + b)
                c = checker.min_clearance(m[None])[0]
                if -9e-5 < c < -1e-5:
                    return m, free, deep
                a, b = (m, b) if c > 0 else (a, m)
    raise AssertionError("no touching pose found")


def test_chord_check_accepts_leaving_a_touching_endpoint_only(rig):
    from robodress.planning import make_chord_check

    joints = np.array(rig.arm_joint_indices)
    checker, _ = make_checker(rig, rig.home, joints)
    touching, free, deep = _touching_pose(rig, checker, joints)
    q_touch, q_free, q_deep = (rig.home.copy() for _ in range(3))
    q_touch[joints], q_free[joints], q_deep[joints] = touching, free, deep
    plain = make_chord_check(rig, rig.home, joints)
    escape = make_chord_check(rig, rig.home, joints, endpoints=(q_touch, q_free))
    assert not plain(q_touch, q_free)[0]  # the first step starts in contact
    assert escape(q_touch, q_free)[0]  # ... and never gets deeper than the start
    assert not escape(q_touch, q_deep)[0]  # going deeper than the endpoint is refused
