"""Planning a joint move and following it tick by tick (shared by track, stretch, drag).

The seed plans traversal and tracking moves once, at the start of the action:
a collision-free path (RRT-Connect between keyframes, shortened and smoothed) timed
within every joint's speed and acceleration limits. Following it is then feed-forward.
"""

from __future__ import annotations

import numpy as np

from robodress.actions.base import ActionContext, Status, StepResult
from robodress.hal.base import JointState
from robodress.planning import JointPath, PlannerSettings, make_chord_check, plan_path
from robodress.planning.timing import Trajectory, time_parameterize

# IK keyframes may touch (the IK's sphere gaps are active at 0 and come back at +-1e-11 m):
# the planner accepts contact within this numerical slack, no penetration beyond it.
# A move starts from the last command, and that may overlap by a little more: when an
# action ends (alignment through the opening) the safety filter brakes within the
# acceleration limits, which carries the command past the last IK answer (measured: 0.6 mm
# into the other arm's sphere on sleeve seed 12). The planner leaves such a start along a
# line on which the overlap never deepens.
PLANNER_SETTINGS = PlannerSettings(margin=-1e-6, endpoint_tolerance=2e-3)
SETTLE_TOLERANCE = 0.02  # [rad] measured vs. final sample before a move counts as done
SETTLE_SECONDS = 1.0  # how long a move may take to settle after its last sample


def plan_through(
    ctx: ActionContext,
    keyframes: list[np.ndarray],
    joints: np.ndarray,
    settings: PlannerSettings | None = None,
) -> tuple[Trajectory, JointPath]:
    """Plan from the last command through ``keyframes`` (full joint vectors) and time it.

    Each leg is a collision-free RRT-Connect path; the legs are joined and timed as
    one path so the motion does not stop at each keyframe.
    """
    q = ctx.last_command()
    waypoints = [q[None]]
    leg_ends = [q]
    nodes = 0
    for goal in keyframes:
        goal = goal.copy()
        held = np.setdiff1d(np.arange(ctx.rig.nq), joints)
        goal[held] = q[held]
        leg = plan_path(
            ctx.rig,
            q,
            goal,
            joints=joints,
            obstacles=ctx.world.obstacles,
            rng=ctx.rng,
            settings=settings or PLANNER_SETTINGS,
        )
        waypoints.append(leg.q[1:])
        nodes += leg.nodes
        leg_ends.append(goal)
        q = goal
    path = JointPath(np.vstack(waypoints), joints, nodes)
    # The straight steps between ticks are certified collision-free too (or, next to a
    # keyframe the IK left touching, no deeper in contact than that keyframe).
    chord_check = make_chord_check(
        ctx.rig,
        path.q[0],
        joints,
        ctx.world.obstacles,
        settings or PLANNER_SETTINGS,
        endpoints=tuple(leg_ends),
    )
    return time_parameterize(path, ctx.backend.limits, ctx.dt, chord_check=chord_check), path


class TrajectoryFollower:
    """Feeds a timed trajectory to the controller, then waits for the rig to settle."""

    def __init__(self, trajectory: Trajectory) -> None:
        self.trajectory = trajectory
        self.k = 0
        self.settle_ticks = 0

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        traj = self.trajectory
        k = min(self.k, len(traj.q) - 1)
        target = traj.q[k]
        self.k += 1
        info = {"progress": round(k / max(len(traj.q) - 1, 1), 3)}
        if self.k < len(traj.q):
            return StepResult(target, info=info)
        self.settle_ticks += 1
        lag = float(np.max(np.abs(state.q - traj.q[-1])))
        info["settle_lag"] = lag
        if lag <= SETTLE_TOLERANCE or self.settle_ticks * ctx.dt >= SETTLE_SECONDS:
            return StepResult(target, Status.DONE, info=info)
        return StepResult(target, info=info)
