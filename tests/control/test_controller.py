"""The controller and the simple primitives on the exact kinematic backend."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.actions.base import ActionContext, ActionPrimitive, Status, StepResult
from robodress.actions.grip import Grip, Idle, Release
from robodress.actions.track import Track
from robodress.control.controller import Controller
from robodress.control.ticklog import TickLog, read_ticklog
from robodress.control.world import World
from robodress.hal.base import CommandReport
from robodress.hal.kinematic import KinematicBackend
from robodress.model import MujocoKinematics


class Greedy(ActionPrimitive):
    """Asks for a pose far outside the speed window every tick."""

    kind = "greedy"

    def __init__(self, target: np.ndarray, ticks: int) -> None:
        super().__init__("greedy")
        self.target = target
        self.ticks = ticks
        self.n = 0

    def step(self, ctx: ActionContext, state) -> StepResult:
        self.n += 1
        status = Status.DONE if self.n >= self.ticks else Status.RUNNING
        return StepResult(self.target, status)


def make(rig, tmp_path=None):
    backend = KinematicBackend(rig)
    backend.connect()
    ctx = ActionContext(backend, rig, MujocoKinematics(rig), World(), np.random.default_rng(0))
    log = TickLog(tmp_path / "ticks.jsonl" if tmp_path else None)
    return backend, ctx, log


def test_track_idle_grip_release_run_in_order_and_are_logged(rig, tmp_path):
    backend, ctx, log = make(rig, tmp_path)
    goal = rig.home.copy()
    goal[rig.joint_index("r_elbow")] += 0.4
    goal[rig.joint_index("r_shoulder_pitch")] += 0.3
    actions = [
        Grip("grip", "l_clamp", "armhole"),
        Track("track", [goal], np.array([7, 8, 9, 10, 11, 12])),
        Idle("idle", 0.2),
        Release("release", "l_clamp"),
    ]
    result = Controller(ctx, log).run(actions)
    log.close()
    assert result.completed and result.failure is None
    assert [o.status for o in result.outcomes] == ["done"] * 4
    np.testing.assert_allclose(backend.read_state().q, goal, atol=1e-6)
    assert backend.grips == {}
    _, ticks = read_ticklog(tmp_path / "ticks.jsonl")
    assert {t["action"] for t in ticks} == {"grip", "track", "idle", "release"}
    assert result.clips == 0  # a timed trajectory never needs clipping
    q = np.array([t["q_cmd"] for t in ticks])
    speed = np.abs(np.diff(q, axis=0)) / rig.control_dt
    assert np.all(speed <= rig.v_max + 1e-6)


def test_the_safety_filter_catches_an_action_that_asks_for_too_much(rig):
    backend, ctx, log = make(rig)
    far = rig.q_max + 1.0
    result = Controller(ctx, log).run([Greedy(far, ticks=30)])
    assert result.completed
    assert result.clips == 30
    q = np.array([r["q_cmd"] for r in log.records])
    assert np.all(q <= rig.q_max + 1e-12)
    assert np.all(np.abs(np.diff(q, axis=0)) <= rig.v_max * rig.control_dt + 1e-12)


def test_an_error_inside_an_action_ends_in_a_safe_stop_with_a_failure_class(rig):
    backend, ctx, log = make(rig)
    goal = rig.home.copy()
    goal[rig.joint_index("r_elbow")] = 5.0  # outside the joint range: the planner refuses
    result = Controller(ctx, log).run([Track("track", [goal], np.array([10]))])
    assert not result.completed
    assert result.failure == "IK or planning failure"
    assert "goal" in result.reason


class Blocked(KinematicBackend):
    """An exact rig one joint of which stops at ``wall`` (an arm pressed against something)."""

    def __init__(self, rig, joint: int, wall: float) -> None:
        super().__init__(rig)
        self.joint, self.wall = joint, wall

    def _wait_for_tick(self) -> float:
        t = super()._wait_for_tick()
        self._q[self.joint] = min(self._q[self.joint], self.wall)
        return t


def test_a_blocked_joint_stops_the_run_and_the_rig_holds_where_it_is(rig):
    elbow = rig.joint_index("r_elbow")
    backend = Blocked(rig, elbow, wall=rig.home[elbow] + 0.1)
    backend.connect()
    ctx = ActionContext(backend, rig, MujocoKinematics(rig), World(), np.random.default_rng(0))
    goal = rig.home.copy()
    goal[elbow] += 1.0
    log = TickLog(None)
    result = Controller(ctx, log).run([Track("track", [goal], np.array([elbow]))])
    assert result.failure == "blocked"
    assert "r_elbow trails its command by 0.4" in result.reason
    assert result.outcomes[-1].failure == "blocked"
    # The command ramps back onto the measured pose: the servo no longer pushes into the wall.
    assert backend.commands[-1][elbow] == pytest.approx(rig.home[elbow] + 0.1)
    moving = [r for r in log.records if "stop" not in r]
    ramp = [r for r in log.records if r.get("stop") == "blocked"]
    assert ramp and len(moving) + len(ramp) == len(log.records) == result.ticks
    # Stopped as soon as the lag passed the bound (0.4 rad), not at the end of the move.
    assert len(moving) < 0.9 / (rig.v_max[elbow] * rig.control_dt)
    # The way back is a ramp: inside the speed and acceleration limits.
    q = np.array([r["q_cmd"] for r in log.records])[:, elbow]
    v = np.diff(q) / rig.control_dt
    assert np.abs(v).max() <= rig.v_max[elbow] + 1e-6
    assert np.abs(np.diff(v)).max() <= rig.a_max[elbow] * rig.control_dt + 1e-4


class WriteBlocked(KinematicBackend):
    """An exact rig whose writes are refused for a few ticks (a Dynamixel stale read)."""

    def __init__(self, rig, blocked: range) -> None:
        super().__init__(rig)
        self.blocked, self.n = blocked, 0

    def send_positions(self, q_target, seek=False):
        self.n += 1
        if self.n in self.blocked:  # what DynamixelBackend does when a write is blocked: brake
            q = self.hold().q_commanded
            return CommandReport(q, q_target, np.abs(q - q_target) > 1e-12, True, ("blocked",))
        return super().send_positions(q_target, seek)


def distance_to_polyline(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Max-norm distance of each point to the joint-space polyline through ``vertices``."""
    a, b = vertices[:-1], vertices[1:]
    ab = b - a
    t = np.einsum("pnd,nd->pn", points[:, None] - a[None], ab) / np.maximum(
        np.einsum("nd,nd->n", ab, ab), 1e-300
    )
    foot = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - foot, axis=2).min(axis=1)


def test_a_move_whose_commands_were_held_resumes_on_its_path_unclipped(rig):
    elbow, shoulder = rig.joint_index("r_elbow"), rig.joint_index("r_shoulder_pitch")
    backend = WriteBlocked(rig, blocked=range(20, 26))
    backend.connect()
    ctx = ActionContext(backend, rig, MujocoKinematics(rig), World(), np.random.default_rng(0))
    goal = rig.home.copy()
    goal[elbow] += 0.8
    goal[shoulder] += 0.5
    corner = rig.home.copy()
    corner[elbow] += 0.8  # elbow first, then shoulder: a path with a corner to cut
    track = Track("track", [corner, goal], np.array([shoulder, elbow]))
    log = TickLog(None)
    result = Controller(ctx, log).run([track])
    assert result.completed
    held = [r["held"] for r in log.records]
    assert sum(held) == 6
    # The only commands that differ from their target are the refused writes themselves.
    assert all(r["held"] for r in log.records if r["clipped"])
    assert track._follower.retimes >= 1
    q = np.array([r["q_cmd"] for r in log.records])
    vertices = np.array([rig.home, corner, goal])
    # Every command lies on the planned path (the timing cuts corners by < 1 mrad).
    assert distance_to_polyline(q, vertices).max() < 1e-3
    np.testing.assert_allclose(q[-1], goal, atol=1e-9)


def test_a_gripper_stopped_by_the_cloth_is_not_a_stall(rig):
    clamp = rig.joint_index("l_clamp")
    backend = Blocked(rig, clamp, wall=rig.home[clamp])  # it never closes
    backend.connect()
    ctx = ActionContext(backend, rig, MujocoKinematics(rig), World(), np.random.default_rng(0))
    goal = rig.home.copy()
    goal[clamp] = rig.q_max[clamp]
    result = Controller(ctx, TickLog(None)).run([Greedy(goal, ticks=60)])
    assert result.completed and result.failure is None


@pytest.mark.parametrize("bad", ["left_foot"])
def test_grip_on_an_unknown_effector_fails_cleanly(rig, bad):
    backend, ctx, log = make(rig)
    result = Controller(ctx, log).run([Grip("grip", bad, "armhole")])
    assert not result.completed and "left_foot" in result.reason


class Slow(ActionPrimitive):
    """Takes longer than a control period every tick."""

    kind = "slow"

    def __init__(self, ticks: int) -> None:
        super().__init__("slow")
        self.ticks = ticks
        self.n = 0

    def step(self, ctx: ActionContext, state) -> StepResult:
        import time

        time.sleep(ctx.dt * 1.2)
        self.n += 1
        return StepResult(None, Status.DONE if self.n >= self.ticks else Status.RUNNING)


def test_repeated_overruns_halve_the_speeds_then_stop_safely(rig):
    backend, ctx, log = make(rig)
    v0 = backend.limits.v_max.copy()
    result = Controller(ctx, log, realtime=True, max_overruns=3).run([Slow(ticks=50)])
    assert not result.completed and result.failure == "overrun"
    assert result.overruns == 6
    np.testing.assert_allclose(backend.limits.v_max, 0.5 * v0)
    assert backend.speed_scale == 0.5


def test_traversal_keyframes_skip_targets_out_of_reach(rig):
    from robodress.actions.solvers import SolverCache
    from robodress.actions.traverse import solve_keyframes
    from robodress.errors import IKError
    from robodress.ik import IKTerms

    _, ctx, _ = make(rig)
    p = ctx.kin.site_pose(rig.home, "r_hand").p_world
    far = p + np.array([0.0, 0.0, 3.0])  # 3 m up: out of any arm's reach
    near = [p + np.array([0.0, 0.0, -0.02 * k]) for k in (1, 2)]
    key = (["r_hand"], list(rig.effector("r_hand").chain), IKTerms())
    solvers = SolverCache(rig, max_obstacles=0)
    frames = solve_keyframes(ctx, key, solvers, [far, near[0], far, near[1], far])
    assert len(frames) == 2  # the reachable targets, in order
    for q, target in zip(frames, near):
        assert np.linalg.norm(ctx.kin.site_pose(q, "r_hand").p_world - target) < 0.03
    with pytest.raises(IKError, match="keyframe 1/2"):
        solve_keyframes(ctx, key, solvers, [far, far])
    with pytest.raises(IKError, match="keyframe 1/2"):
        solve_keyframes(ctx, key, solvers, [far, near[0]], as_far_as_reachable=False)


def test_rotate_about_keeps_the_along_axis_part_and_the_length():
    from robodress.actions.traverse import rotate_about

    axis = np.array([0.0, 0.6, 0.8])
    v = np.array([0.3, -0.2, 0.5])
    for angle in (0.3, -1.2, np.pi / 2):
        w = rotate_about(v, axis, angle)
        assert np.isclose(np.linalg.norm(w), np.linalg.norm(v))
        assert np.isclose(w @ axis, v @ axis)
        across_v, across_w = v - (v @ axis) * axis, w - (w @ axis) * axis
        cos = across_v @ across_w / (np.linalg.norm(across_v) * np.linalg.norm(across_w))
        assert np.isclose(cos, np.cos(angle))
    np.testing.assert_allclose(rotate_about(np.array([1.0, 0, 0]), np.array([0, 0, 1.0]),
                                            np.pi / 2), [0.0, 1.0, 0.0], atol=1e-12)  # fmt: skip


def test_drag_turns_its_offset_about_the_limb_around_a_blocked_target(rig):
    """A drag target blocked by the body is reached with the offset turned about the limb,
    and the turn is kept for the next target rather than twisted back."""
    from robodress.actions.solvers import SolverCache
    from robodress.actions.traverse import Drag
    from robodress.planning import ObstacleSpheres

    _, ctx, _ = make(rig)
    p = ctx.kin.site_pose(rig.home, "r_hand").p_world
    axis = np.array([1.0, 0.0, 0.0])
    offset = np.array([0.0, 0.0, 0.08])
    limb = [p + np.array([0.02, 0.0, -0.08]), p + np.array([0.05, 0.0, -0.08])]
    blocked = limb[0] + offset  # the first target sits inside a body sphere
    ctx.world.obstacles = ObstacleSpheres(blocked[None, :], np.array([0.05]))
    drag = Drag("drag", "r_hand", ["r_elbow"], np.zeros(3), 30.0,
                SolverCache(rig, max_obstacles=1))  # fmt: skip
    keyframes = drag._solve_turning(ctx, limb, [axis, axis], offset)
    assert len(keyframes) == 2
    turn = drag.turns[0]
    assert turn != 0 and drag.turns == [turn, turn]
    hand = ctx.kin.site_pose(keyframes[0], "r_hand").p_world
    assert np.linalg.norm(hand - blocked) > 0.05  # went around the sphere ...
    turned = limb[0] + np.array([0.0, -np.sin(np.radians(turn)), np.cos(np.radians(turn))]) * 0.08
    assert np.linalg.norm(hand - turned) < 0.03  # ... to the turned target, same distance off
    ctx.world.obstacles = ObstacleSpheres.empty()
    drag._solve_turning(ctx, limb, [axis, axis], offset)
    assert drag.turns == [0, 0]  # nothing in the way: no turn


@pytest.mark.parametrize("stop_at", [0.25, 0.5])
def test_a_move_stopped_at_max_seconds_brakes_to_rest_along_its_path(rig, stop_at):
    elbow, shoulder = rig.joint_index("r_elbow"), rig.joint_index("r_shoulder_pitch")
    backend, ctx, log = make(rig)
    corner, goal = rig.home.copy(), rig.home.copy()
    corner[elbow] += 0.8
    goal[elbow] += 0.8
    goal[shoulder] += 0.5
    track = Track("track", [corner, goal], np.array([shoulder, elbow]))
    result = Controller(ctx, log).run([track], max_seconds=stop_at)
    assert result.completed and result.reason == f"reached max_seconds={stop_at:g}"
    ramp = [i for i, r in enumerate(log.records) if r.get("stop") == "max_seconds"]
    assert len(ramp) >= 3 and ramp == list(range(ramp[0], len(log.records)))
    q = np.array([r["q_cmd"] for r in log.records])
    v = np.diff(q, axis=0) / rig.control_dt
    assert np.abs(v[ramp[0] - 1]).max() > 0.5  # moving when the time was up
    assert np.abs(v[-1]).max() < 1e-9 and backend.at_rest
    # The ramp stays on the planned path (the corner cut by the timing aside: < 1 mrad).
    assert distance_to_polyline(q, np.array([rig.home, corner, goal])).max() < 1e-3
    assert log.check.max_accel_ratio <= 1.0 and log.check.ticks == len(q)  # before rounding
