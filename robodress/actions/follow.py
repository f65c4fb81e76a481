"""Planning a joint move and following it tick by tick (shared by track, stretch, drag).

The seed plans traversal and tracking moves once, at the start of the action:
a collision-free path (RRT-Connect between keyframes, shortened and smoothed) timed
within every joint's speed and acceleration limits. Following it is then feed-forward.
"""

from __future__ import annotations

import numpy as np

from robodress.actions.base import ActionContext, Status, StepResult
from robodress.failures import Failure
from robodress.hal.base import JointState
from robodress.planning import JointPath, PlannerSettings, make_chord_check, plan_path
from robodress.planning.timing import ChordCheck, Trajectory, time_parameterize

# IK keyframes may touch (the IK's sphere gaps are active at 0 and come back at +-1e-11 m):
# the planner accepts contact within this numerical slack, no penetration beyond it.
# A move starts from the last command. Alignment brakes past its last IK answer along a
# ramp it checked (no sphere closer than contact), and a start in contact stays allowed
# up to 2 mm: the
# planner leaves such a start along a line on which the overlap never deepens. A goal gets
# only the IK's numerical slack: the move would command it and hold it (a named pose
# raised the dressed arm 1.07 mm into the clamp on camera-fed sleeve seed 10).
PLANNER_SETTINGS = PlannerSettings(margin=-1e-6, endpoint_tolerance=2e-3, goal_tolerance=1e-6)
SETTLE_TOLERANCE = 0.02  # [rad] measured vs. final sample before a move counts as done
SETTLE_SECONDS = 1.0  # how long a move may take to settle after its last sample
OFF_TRAJECTORY = 1e-6  # [rad] a command this far from its sample was held or clipped
REFUSED_SECONDS = 1.0  # a move whose commands keep being refused this long fails


def plan_through(
    ctx: ActionContext,
    keyframes: list[np.ndarray],
    joints: np.ndarray,
    settings: PlannerSettings | None = None,
) -> tuple[TrajectoryFollower, JointPath]:
    """Plan from the last command through ``keyframes`` (full joint vectors) and time it.

    Each leg is a collision-free RRT-Connect path; the legs are joined and timed as
    one path so the motion does not stop at each keyframe. Returns the follower that
    feeds the timed path to the controller, and the path.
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
    trajectory = time_parameterize(path, ctx.backend.limits, ctx.dt, chord_check=chord_check)
    arm = np.intersect1d(joints, ctx.rig.arm_joint_indices)
    return TrajectoryFollower(trajectory, chord_check, arm), path


class TrajectoryFollower:
    """Feeds a timed trajectory to the controller, then waits for the rig to settle.

    The samples are certified (on the planned path, straight steps between them checked)
    only while the safety filter passes each one unchanged. When the backend held a
    command (a Dynamixel write blocked by a stale read) or the filter clipped one, the
    trajectory is no longer where the rig is: the follower brakes the command to rest
    (a ramp along its last step) and times the rest of the path again from there,
    rather than letting the filter chase later samples off the path.

    Args:
        trajectory: The timed path; ``q[0]`` is the last command when following starts.
        chord_check: The plan's chord check (see :func:`plan_through`), used again for
            the re-timed rest.
        watched: The joints whose commands must match the samples (default: all). A
            gripper the backend drives toward open or closed is left out.
    """

    def __init__(
        self,
        trajectory: Trajectory,
        chord_check: ChordCheck | None = None,
        watched: np.ndarray | None = None,
    ) -> None:
        self.trajectory = trajectory
        self.chord_check = chord_check
        nq = trajectory.q.shape[1]
        self.watched = np.arange(nq) if watched is None else np.asarray(watched, int)
        self.unwatched = np.setdiff1d(np.arange(nq), self.watched)
        self.k = 0
        self.settle_ticks = 0
        self.retimes = 0
        self.retimes_in_a_row = 0
        self._brake: tuple[float, float] | None = None  # (sample, rate) of a stop

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        traj = self.trajectory
        if self.k > 0:
            sent = min(self.k, len(traj.q)) - 1  # index of the last sample sent
            last = ctx.last_command()
            w = self.watched
            if np.max(np.abs(last[w] - traj.q[sent, w]), initial=0.0) > OFF_TRAJECTORY:
                if self.retimes_in_a_row * ctx.dt >= REFUSED_SECONDS:
                    reason = f"the rig refused or changed its commands for {REFUSED_SECONDS:g} s"
                    return StepResult(None, Status.FAILED, Failure.BLOCKED, reason, stop=True)
                return self._retime(ctx, last, sent)
            self.retimes_in_a_row = 0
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

    def brake_target(self, ctx: ActionContext) -> np.ndarray | None:
        """One tick of a stop along the trajectory itself (None: off it, or at its end).

        The rest of the trajectory is replayed at a rate r (samples per tick) falling from
        1 to 0, as fast as the safety box allows (bisected each tick): every command lies
        on the chords the plan certified, and the rig rests on the path.
        """
        traj = self.trajectory
        if self._brake is None:
            sent = min(self.k, len(traj.q)) - 1
            if sent < 0 or np.max(np.abs(ctx.last_command() - traj.q[sent])) > OFF_TRAJECTORY:
                return None
            self._brake = (float(sent), 1.0)
        u, rate = self._brake
        if u >= len(traj.q) - 1 or rate <= 0.0:
            return None
        box = ctx.backend.command_box()
        lo, hi = 0.0, rate  # the smallest rate whose next command is in the box
        if not box.contains(self._at(u + hi)):
            return None
        if not box.contains(self._at(u)):
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if not box.contains(self._at(u + mid)) else (lo, mid)
        else:
            hi = 0.0
        self._brake = (u + hi, hi)
        return self._at(u + hi)

    def _at(self, u: float) -> np.ndarray:
        """The trajectory at fractional sample ``u`` (on the chord between two samples)."""
        q = self.trajectory.q
        i = min(int(np.floor(u)), len(q) - 2)
        return q[i] + (u - i) * (q[i + 1] - q[i])

    def _retime(self, ctx: ActionContext, last: np.ndarray, sent: int) -> StepResult:
        """Brake to rest, then time the path's rest from where the command rests."""
        if not ctx.backend.at_rest:
            # The stop ramp runs on along the last step (inside the acceleration limits).
            return StepResult(None, info={"braking": True}, stop=True)
        traj, w = self.trajectory, self.watched
        # The sample nearest the real command, among those sent: the path goes on after it.
        j = int(np.argmin(np.max(np.abs(traj.q[: sent + 1, w] - last[w]), axis=1)))
        rest = np.vstack([last[None], traj.q[j + 1 :]])
        rest[:, self.unwatched] = last[self.unwatched]  # the backend drives those (a gripper)
        self.trajectory = time_parameterize(
            rest, ctx.backend.limits, ctx.dt, chord_check=self.chord_check
        )
        self.k = 1  # this tick holds ``last`` = the new q[0]
        self.retimes += 1
        self.retimes_in_a_row += 1
        return StepResult(None, info={"retimed": self.retimes}, stop=True)
