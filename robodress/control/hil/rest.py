"""Starting from rest: ramp into the joint range and out of contact, never reducing clearance.

A rig switched on where it rests (arms hanging, collision spheres touching the torso, a
joint a hair outside its calibrated range) is physical, but neither the planner nor the
shadow accepts that pose. :func:`exit_path` finds a short joint path from it on which
the shadow's clearance never decreases, out-of-range joints move only toward their
range, and which ends inside the range with ``margin`` of clearance; :class:`LeaveRest`
follows it, timed within the speed and acceleration limits. Only a pose from which no
such path exists is refused.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robodress.actions.base import ActionContext, ActionPrimitive, StepResult
from robodress.actions.follow import TrajectoryFollower
from robodress.errors import SafetyError
from robodress.hal.base import JointState
from robodress.planning.timing import time_parameterize

Clearance = Callable[[np.ndarray], float]

#: Clearance the path ends with [m]: enough for the planner, which admits no contact.
EXIT_MARGIN = 0.005
#: Numerical slack of "never lower" [m] (the clearance of two poses computed apart).
CLEARANCE_SLACK = 1e-7
#: How far inside its range an out-of-range joint is brought [rad].
RANGE_INSET = 0.01
_STEP = 0.01  # joint-space step of the path [rad]
_GRAD_STEP = 1e-3  # finite-difference step of the clearance gradient [rad]
_MAX_STEPS = 400


def needs_exit(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, gap: float,
               tolerance: float) -> bool:
    """Whether a pose must be left first: outside the range, or overlapping beyond ``tolerance``."""
    return bool(np.any(q < q_min) or np.any(q > q_max) or gap < -tolerance)


def _gradient(clearance: Clearance, q: np.ndarray, joints: np.ndarray) -> np.ndarray:
    g = np.zeros_like(q)
    for j in joints:
        dq = np.zeros_like(q)
        dq[j] = _GRAD_STEP
        g[j] = (clearance(q + dq) - clearance(q - dq)) / (2 * _GRAD_STEP)
    return g


def exit_path(
    q_rest: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    joints: np.ndarray,
    clearance: Clearance,
    margin: float = EXIT_MARGIN,
) -> np.ndarray:
    """Waypoints (m, nq) from ``q_rest`` into the range and ``margin`` clear of contact.

    Each step moves the out-of-range joints toward their range and climbs the clearance
    (its finite-difference gradient over ``joints``); a step is taken only when the
    clearance at its end and its middle is no lower than where it starts. Joints not in
    ``joints`` and already in range do not move.

    Raises:
        SafetyError: No step raises the clearance (or reaches the range): the message
            says what to do.
    """
    q = np.asarray(q_rest, dtype=float).copy()
    joints = np.asarray(joints, dtype=int)
    lo_in, hi_in = q_min + RANGE_INSET, q_max - RANGE_INSET
    path = [q.copy()]
    c = clearance(q)
    for _ in range(_MAX_STEPS):
        below, above = q < q_min, q > q_max
        if c >= margin and not below.any() and not above.any():
            return np.array(path)
        to_range = np.where(below, 1.0, 0.0) - np.where(above, 1.0, 0.0)
        climb = np.zeros_like(q)
        if c < margin:
            g = _gradient(clearance, q, joints)
            norm = np.linalg.norm(g)
            climb = g / norm if norm > 0 else climb
        took = False
        for d in (to_range + climb, climb, to_range):
            n = np.linalg.norm(d)
            if n == 0:
                continue
            d = d / n
            for s in _STEP * 0.5 ** np.arange(6):
                nxt = q + s * d
                # Out-of-range joints stop inside their range; the others stay in it.
                nxt = np.where(below, np.minimum(nxt, lo_in), nxt)
                nxt = np.where(above, np.maximum(nxt, hi_in), nxt)
                inside = ~(below | above)
                nxt = np.where(inside, np.clip(nxt, q_min, q_max), nxt)
                c_next = clearance(nxt)
                if c_next >= c and clearance(0.5 * (q + nxt)) >= c:
                    q, c, took = nxt, c_next, True
                    break
            if took:
                break
        if not took:
            break
        path.append(q.copy())
    raise SafetyError(
        f"no move from the rest pose raises the clearance ({1e3 * c:.1f} mm) into the joint "
        "range: with torque off, move the arms apart and into range by hand, then start again"
    )


class LeaveRest(ActionPrimitive):
    """Follow :func:`exit_path` from where the rig rests, timed within the limits.

    Args:
        label: Name in logs.
        joints: The joints that may move to climb the clearance (the arms).
        clearance: The shadow's clearance [m] of a pose.
        margin: Clearance to end with [m].
        path: The exit path already planned from the rest pose (the session prints it);
            planned again at start if the rig's last command is not where it begins.
    """

    kind = "leave_rest"

    def __init__(self, label: str, joints: np.ndarray, clearance: Clearance,
                 margin: float = EXIT_MARGIN, path: np.ndarray | None = None) -> None:
        super().__init__(label)
        self.joints = np.asarray(joints, dtype=int)
        self.clearance = clearance
        self.margin = margin
        self.path = path
        self._follower: TrajectoryFollower | None = None

    def start(self, ctx: ActionContext, state: JointState) -> None:
        super().start(ctx, state)
        lim = ctx.backend.limits
        q_start = ctx.last_command()
        if self.path is None or not np.array_equal(self.path[0], q_start):
            self.path = exit_path(q_start, lim.q_min, lim.q_max, self.joints,
                                  self.clearance, self.margin)

        def never_lower(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            """Each step between two commands keeps the clearance (or raises it)."""
            c = self.clearance
            return np.array([c(y) >= c(x) - CLEARANCE_SLACK for x, y in zip(a, b)])

        trajectory = time_parameterize(self.path, lim, ctx.dt, chord_check=never_lower)
        self._follower = TrajectoryFollower(trajectory, never_lower)

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        return self._follower.step(ctx, state)
