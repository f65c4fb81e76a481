"""Plan a collision-free, shortened and smoothed joint path for a subset of the rig's joints.

:func:`plan_path` is what the traversal and tracking actions call: it builds a
:class:`~robodress.planning.collision.SphereChecker` for the active joints
(others held at ``q_start``), runs RRT-Connect, then shortcutting and corner
cutting, all with the same certified edge checks. The result is a
:class:`JointPath` of full joint vectors whose first row is ``q_start``
exactly; :func:`robodress.planning.timing.time_parameterize` turns it into a
trajectory at the control rate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from robodress.errors import PlanningError
from robodress.model.rig import RigModel
from robodress.planning.collision import ObstacleSpheres, SphereChecker
from robodress.planning.motion import DEFAULT_RESOLUTION, MotionChecker
from robodress.planning.rrt_connect import PlanStatus, rrt_connect
from robodress.planning.smoothing import cut_corners, path_length, reduce_vertices, shortcut
from robodress.planning.timing import Trajectory, time_parameterize
from robodress.safety import JointLimits


@dataclass(frozen=True)
class PlannerSettings:
    """Tuning of :func:`plan_path` (defaults fit the reference rig).

    Attributes:
        step: Largest joint step between RRT nodes [rad].
        max_iterations: RRT iteration budget.
        max_nodes: RRT node budget.
        shortcut_rounds: Rounds of random shortcuts.
        shortcut_batch: Shortcut candidates per round.
        corner_rounds: Rounds of corner cutting.
        margin: Required clearance between spheres [m].
        resolution: Edge-check resolution near contact [rad] (see :mod:`.motion`).
        endpoint_tolerance: A start or goal may overlap by this much [m] (an IK keyframe on
            an active sphere constraint, re-checked by the IK to 1e-4 m); the path then
            first leaves the overlap along a short segment that never deepens it.
        goal_tolerance: The goal's own overlap bound [m], when it should be stricter than
            the start's (None: ``endpoint_tolerance``). A start in contact is where the rig
            is; a goal in contact is a pose the move would command and then hold.
        joint_tolerance: A start or goal may lie this far outside a joint limit [rad].
    """

    step: float = 0.4
    max_iterations: int = 4000
    max_nodes: int = 40000
    shortcut_rounds: int = 12
    shortcut_batch: int = 16
    corner_rounds: int = 4
    margin: float = 0.0
    resolution: float = DEFAULT_RESOLUTION
    endpoint_tolerance: float = 1e-4
    goal_tolerance: float | None = None
    joint_tolerance: float = 1e-6


@dataclass(frozen=True)
class JointPath:
    """A collision-free polyline in joint space.

    Attributes:
        q: Waypoints as full joint vectors [rad], shape (n, nq); row 0 is the start exactly,
            the last row the goal exactly; joints not in ``joints`` are constant.
        joints: Indices of the joints that move, shape (d,).
        nodes: RRT nodes in both trees (2 when the straight line was free).
        raw_length: L2 length of the RRT path before shortening [rad].
        info: Extra notes (e.g. ``keyframes`` for a path joined through keyframes).
    """

    q: np.ndarray
    joints: np.ndarray
    nodes: int = 0
    raw_length: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def length(self) -> float:
        """L2 length over the moving joints [rad]."""
        return path_length(self.q[:, self.joints])


def make_checker(
    rig: RigModel,
    q_hold: np.ndarray,
    joints: np.ndarray | None = None,
    obstacles: ObstacleSpheres | None = None,
    settings: PlannerSettings | None = None,
) -> tuple[SphereChecker, MotionChecker]:
    """The state and edge checkers :func:`plan_path` uses (for re-checks and baselines)."""
    settings = settings or PlannerSettings()
    joints = rig.arm_joint_indices if joints is None else np.asarray(joints, dtype=int)
    checker = SphereChecker(rig, joints, q_hold, obstacles, margin=settings.margin)
    return checker, MotionChecker(checker, settings.resolution)


def make_chord_check(
    rig: RigModel,
    q_hold: np.ndarray,
    joints: np.ndarray | None = None,
    obstacles: ObstacleSpheres | None = None,
    settings: PlannerSettings | None = None,
    endpoints: tuple[np.ndarray, ...] = (),
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A batched edge check over full joint vectors, for ``time_parameterize(chord_check=)``.

    Args:
        rig: The rig.
        q_hold: Full joint vector holding the joints not in ``joints`` [rad], shape (nq,).
        joints: The moving joints (default: all arm joints).
        obstacles: Static obstacle spheres.
        settings: Planner tuning (margin, resolution).
        endpoints: The path's start and goal (full joint vectors). When one overlaps within
            the planner's ``endpoint_tolerance``, :func:`plan_path` leaves it along a line on
            which the overlap never gets deeper; a chord that overlaps no deeper than the
            deepest overlapping endpoint passes too, so the timing accepts that escape.
    """
    settings = settings or PlannerSettings()
    checker, motion = make_checker(rig, q_hold, joints, obstacles, settings)
    j = checker.joints
    ends = [np.asarray(q, dtype=float)[j] for q in endpoints]
    floor = min([0.0, *(float(checker.min_clearance(q[None])[0]) for q in ends)])

    def check(A: np.ndarray, B: np.ndarray) -> np.ndarray:
        A, B = np.atleast_2d(A)[:, j], np.atleast_2d(B)[:, j]
        ok = np.asarray(motion.segments_valid(A, B), dtype=bool)
        if floor >= 0.0 or ok.all():
            return ok
        for k in np.flatnonzero(~ok):
            n = max(2, int(np.ceil(np.abs(B[k] - A[k]).max() / 1e-3)) + 1)
            line = A[k] + np.linspace(0.0, 1.0, n)[:, None] * (B[k] - A[k])
            inside = checker.in_limits(line).all()
            ok[k] = inside and checker.min_clearance(line).min() >= floor - 1e-12
        return ok

    return check


def plan_path(
    rig: RigModel,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    joints: np.ndarray | None = None,
    obstacles: ObstacleSpheres | None = None,
    rng: np.random.Generator | None = None,
    settings: PlannerSettings | None = None,
    time_budget: float | None = None,
    clock: Callable[[], float] | None = None,
) -> JointPath:
    """Collision-free, shortened and smoothed path from ``q_start`` to ``q_goal``.

    Args:
        rig: The rig.
        q_start: Start, full joint vector [rad], shape (nq,). Joints outside ``joints`` are
            held at these values.
        q_goal: Goal, shape (nq,); must equal ``q_start`` outside ``joints``.
        joints: Indices of the joints to move (default: all arm joints).
        obstacles: Static obstacle spheres (e.g. a mannequin arm); the torso is in the rig.
        rng: Random generator (required: results are reproducible for a seed).
        settings: Planner tuning.
        time_budget: Optional wall-clock budget for the RRT [s]; needs ``clock``.
        clock: Time source for ``time_budget`` (e.g. ``time.perf_counter``).

    Raises:
        PlanningError: status ``start_in_collision``, ``goal_in_collision``, ``timeout`` or
            ``invalid_input``, with the node count. Never returns a path through a collision.
    """
    if rng is None:
        raise PlanningError(PlanStatus.INVALID_INPUT.value, "pass a numpy.random.Generator")
    settings = settings or PlannerSettings()
    q_start = np.asarray(q_start, dtype=float)
    q_goal = np.asarray(q_goal, dtype=float)
    if q_start.shape != (rig.nq,) or q_goal.shape != (rig.nq,):
        raise PlanningError(PlanStatus.INVALID_INPUT.value, f"q_start, q_goal must be ({rig.nq},)")
    if not (np.all(np.isfinite(q_start)) and np.all(np.isfinite(q_goal))):
        raise PlanningError(PlanStatus.INVALID_INPUT.value, "q_start and q_goal must be finite")
    joints = rig.arm_joint_indices if joints is None else np.asarray(joints, dtype=int)
    held = np.setdiff1d(np.arange(rig.nq), joints)
    if np.any(np.abs(q_goal[held] - q_start[held]) > 1e-12):
        raise PlanningError(
            PlanStatus.INVALID_INPUT.value, f"the goal moves joints {held.tolist()} not planned for"
        )
    checker, motion = make_checker(rig, q_start, joints, obstacles, settings)
    if checker.fixed_clearance < -settings.endpoint_tolerance:
        raise PlanningError(
            PlanStatus.START_INVALID.value,
            f"the held joints alone are in collision ({checker.fixed_clearance:.2e} m)",
        )
    start_tolerance = settings.endpoint_tolerance
    goal_tolerance = start_tolerance if settings.goal_tolerance is None else settings.goal_tolerance
    a = _endpoint(
        checker, q_start[joints], settings, start_tolerance, rng, PlanStatus.START_INVALID, "start"
    )
    b = _endpoint(
        checker, q_goal[joints], settings, goal_tolerance, rng, PlanStatus.GOAL_INVALID, "goal"
    )
    result = rrt_connect(
        a[-1],
        b[-1],
        sample=lambda g: g.uniform(checker.lower, checker.upper),
        is_valid=motion.is_valid,
        valid_prefix=motion.valid_prefix,
        rng=rng,
        step=settings.step,
        max_iterations=settings.max_iterations,
        max_nodes=settings.max_nodes,
        time_budget=time_budget,
        clock=clock,
    )
    sub = smooth_path(result.path, motion, rng, settings)
    sub = np.concatenate([a[:-1], sub, b[:-1][::-1]])
    sub[0], sub[-1] = q_start[joints], q_goal[joints]
    return JointPath(checker.full(sub), joints, result.nodes, path_length(result.path))


def _endpoint(
    checker: SphereChecker,
    q: np.ndarray,
    settings: PlannerSettings,
    tolerance: float,
    rng: np.random.Generator,
    status: PlanStatus,
    what: str,
) -> np.ndarray:
    """The endpoint itself (shape (1, d)) or, when it overlaps within tolerance, [q, q_free].

    ``tolerance`` [m] is the deepest overlap accepted (the start's or the goal's).

    q_free is a nearby valid configuration reached along a segment on which the overlap
    never gets deeper than at ``q`` and the limits hold within ``joint_tolerance``.
    """
    tol_q = settings.joint_tolerance
    inside = np.all((q >= checker.lower - tol_q) & (q <= checker.upper + tol_q))
    clear = float(checker.min_clearance(q[None])[0])
    if not inside:
        raise PlanningError(status.value, f"the {what} is outside the joint limits")
    if clear < -tolerance:
        raise PlanningError(status.value, f"the {what} is in collision ({clear:.2e} m)")
    if clear >= 0.0 and checker.in_limits(q[None])[0]:
        return q[None].copy()
    for radius in (0.002, 0.005, 0.01, 0.02, 0.05):
        cand = np.clip(
            q + rng.uniform(-radius, radius, size=(32, len(q))), checker.lower, checker.upper
        )
        cand = cand[np.argsort(np.linalg.norm(cand - q, axis=1))]
        for c in cand[checker.is_valid(cand)]:
            n = max(2, int(np.ceil(np.abs(c - q).max() / 1e-3)) + 1)
            line = q + np.linspace(0.0, 1.0, n)[:, None] * (c - q)
            if checker.min_clearance(line).min() >= min(clear, 0.0) - 1e-12:
                return np.stack([q, c])
    raise PlanningError(status.value, f"the {what} overlaps ({clear:.2e} m) with no way out")


def smooth_path(
    path: np.ndarray,
    motion: MotionChecker,
    rng: np.random.Generator,
    settings: PlannerSettings | None = None,
) -> np.ndarray:
    """Shortcut and corner-cut a free path (shape (n, d)) with certified edges."""
    settings = settings or PlannerSettings()
    if len(path) > 2:
        path = reduce_vertices(path, motion.segments_valid)
        path = shortcut(
            path, motion.segments_valid, rng, settings.shortcut_rounds, settings.shortcut_batch
        )
    return cut_corners(path, motion.segments_valid, settings.corner_rounds)


def plan_trajectory(
    rig: RigModel,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    limits: JointLimits,
    rng: np.random.Generator,
    joints: np.ndarray | None = None,
    obstacles: ObstacleSpheres | None = None,
    settings: PlannerSettings | None = None,
    dt: float | None = None,
) -> tuple[Trajectory, JointPath]:
    """:func:`plan_path`, then :func:`time_parameterize` with every tick-to-tick step checked.

    Args:
        rig: The rig.
        q_start: Start, full joint vector [rad], shape (nq,).
        q_goal: Goal, shape (nq,).
        limits: Limits of all nq joints (a backend's, possibly speed-scaled).
        rng: Random generator.
        joints: Joints to move (default: all arm joints).
        obstacles: Static obstacle spheres.
        settings: Planner tuning.
        dt: Control period [s] (default ``rig.control_dt``).

    Returns:
        (trajectory, path): trajectory q[0] is ``q_start`` exactly; the straight steps between
        its samples are certified collision-free too.
    """
    path = plan_path(rig, q_start, q_goal, joints, obstacles, rng, settings)
    chords = make_chord_check(rig, path.q[0], path.joints, obstacles, settings)
    traj = time_parameterize(path, limits, rig.control_dt if dt is None else dt, chords)
    return traj, path
