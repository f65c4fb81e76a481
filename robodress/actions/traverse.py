"""Traversal: the seed's feed-forward drag and stretch, planned once at the start.

Both compute a series of effector targets, solve the collision-free IK for each
(keyframes, warm-started from the previous one so consecutive keyframes stay
close), plan collision-free RRT-Connect legs between them, smooth and time the
whole path, and follow it.

- **Stretch**: the limb straightens into the tube along the direction from the
  anchor (the clamp holding the garment) to the effector, with the seed's
  E_stretch term lining the limb's bodies up with that direction. On a fixed torso
  the anchor is held by construction: only the stretching limb's joints move.
- **Drag**: one effector drags the garment along a limb, through path nodes just
  off the surface of the limb's joints (wrist, elbow, shoulder). With ``offset_from``
  it watches that opening on the limb and stops once the opening is at the shoulder
  (``stop_short`` below it): the plan's end is only where the clamp would be, and a rim
  that runs on past the shoulder falls off the end of the arm.
"""

from __future__ import annotations

import logging

import numpy as np

from robodress.actions.base import ActionContext, ActionPrimitive, Status, StepResult
from robodress.actions.follow import PLANNER_SETTINGS, TrajectoryFollower, plan_through
from robodress.actions.solvers import SolverCache
from robodress.cloth import limb_link
from robodress.errors import IKError, UnknownNameError
from robodress.failures import Failure
from robodress.hal.base import JointState
from robodress.ik import IKRequest, IKResult, IKSolver, IKTerms
from robodress.perception.estimator import StaleEstimateError

log = logging.getLogger(__name__)

TARGET_SPACING = 0.04  # [m] between consecutive keyframe targets
# [m] a keyframe further than this from its target fails the plan; cloth needs no finer
# aim, and a path node just off a limb may lie a centimetre or two out of reach.
KEYFRAME_TOLERANCE = 0.03
PLANNER_SLACK = -PLANNER_SETTINGS.margin  # contact the planner accepts as a start or goal
KEYFRAME_MARGIN = 0.005  # [m] keyframes keep this far from static body parts
# [deg] turns of a drag's offset about the limb tried for a target out of reach
TURN_ANGLES = tuple(range(-90, 91, 15))
# [m] the hand, for the drag's watch on the opening: the limb's axis runs on along the
# forearm past the wrist (the path nodes do not name a hand tip)
HAND_LENGTH = 0.09


def straight_targets(start: np.ndarray, goal: np.ndarray, spacing: float) -> list[np.ndarray]:
    """Points from ``start`` (excluded) to ``goal`` (included) at most ``spacing`` apart."""
    n = max(1, int(np.ceil(np.linalg.norm(goal - start) / spacing)))
    return [start + (goal - start) * (k / n) for k in range(1, n + 1)]


def rotate_about(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``v`` turned by ``angle`` [rad] about the unit ``axis`` (Rodrigues' formula)."""
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * np.dot(axis, v) * (1.0 - c)


def solve_target(
    ctx: ActionContext,
    solver: IKSolver,
    target: np.ndarray,
    q: np.ndarray,
    stretch_direction: np.ndarray | None = None,
) -> tuple[IKResult | None, str]:
    """One collision-free IK keyframe for ``target`` from ``q``: (result, "") or (None, why)."""
    result = solver.solve(
        IKRequest(
            targets=target,
            q_n=q,
            q_ref=q,
            box=None,
            stretch_direction=stretch_direction,
            obstacles=ctx.world.obstacle_rows(KEYFRAME_MARGIN),
            q_init=q,
        )
    )
    if result.residual > KEYFRAME_TOLERANCE or result.min_clearance < -PLANNER_SLACK:
        why = (
            f"{result.residual:.3f} m from its target, clearance "
            f"{result.min_clearance * 1e3:.2f} mm ({result.reason or result.status})"
        )
        return None, why
    return result, ""


def solve_keyframes(
    ctx: ActionContext,
    solver_key: tuple[list[str], list[int], IKTerms],
    solvers: SolverCache,
    targets: list[np.ndarray],
    stretch_direction: np.ndarray | None = None,
    as_far_as_reachable: bool = True,
) -> list[np.ndarray]:
    """Collision-free IK keyframes for ``targets``, each warm-started from the last.

    With ``as_far_as_reachable`` the traversal ends at the last reachable target (a limb
    stretched to its full length, a drag that runs out of reach near the shoulder), and
    targets out of reach on the way are skipped; only when no target is reachable is it
    an error.
    """
    effectors, active, terms = solver_key
    solver = solvers.get(effectors, active, terms)
    q = ctx.last_command()
    keyframes: list[np.ndarray] = []
    first_miss: str | None = None
    for i, target in enumerate(targets):
        result, why = solve_target(ctx, solver, target, q, stretch_direction)
        if result is None:
            miss = f"keyframe {i + 1}/{len(targets)}: {why}"
            first_miss = first_miss or miss
            if not as_far_as_reachable:
                raise IKError(miss)
            # A target out of reach is skipped: the path goes on to the next one that is
            # reachable (warm-started from the last keyframe), and the traversal ends at the
            # last reachable target.
            log.info("traversal skips target %d/%d: %s", i + 1, len(targets), why)
            continue
        q = result.q
        keyframes.append(q)
    if not keyframes:
        raise IKError(first_miss or "no targets")
    return keyframes


class _PlannedTraversal(ActionPrimitive):
    """A traversal that plans keyframes at start and follows the timed path."""

    def __init__(self, label: str, effector: str, max_seconds: float, solvers: SolverCache) -> None:
        super().__init__(label)
        self.effector = effector
        self.max_seconds = max_seconds
        self.solvers = solvers
        self._follower: TrajectoryFollower | None = None

    def plan(self, ctx: ActionContext, state: JointState) -> list[np.ndarray]:
        raise NotImplementedError

    def start(self, ctx: ActionContext, state: JointState) -> None:
        super().start(ctx, state)
        joints = np.array(ctx.rig.effector(self.effector).chain)
        keyframes = self.plan(ctx, state)
        self._follower, path = plan_through(ctx, keyframes, joints)
        self.planned_nodes = path.nodes

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        if self._follower is None:
            return StepResult(None, Status.FAILED, Failure.PLANNING, "not planned")
        if self.elapsed(state) > self.max_seconds:
            return StepResult(None, Status.FAILED, Failure.TIMEOUT, f"over {self.max_seconds:g} s")
        return self._follower.step(ctx, state)

    def stop_target(self, ctx: ActionContext) -> np.ndarray | None:
        """Brake along the planned trajectory (see :meth:`TrajectoryFollower.brake_target`)."""
        return None if self._follower is None else self._follower.brake_target(ctx)


class Stretch(_PlannedTraversal):
    """Straighten the effector's limb by ``distance`` along anchor -> effector."""

    kind = "stretch"

    def __init__(
        self,
        label: str,
        effector: str,
        anchor: str,
        distance: float,
        max_seconds: float,
        solvers: SolverCache,
        stretch_weight: float = 0.02,
    ) -> None:
        super().__init__(label, effector, max_seconds, solvers)
        self.anchor = anchor
        self.distance = distance
        self.stretch_weight = stretch_weight

    def plan(self, ctx: ActionContext, state: JointState) -> list[np.ndarray]:
        q = ctx.last_command()
        p = ctx.kin.site_pose(q, self.effector).p_world
        p_anchor = ctx.kin.site_pose(q, self.anchor).p_world
        d = p - p_anchor
        d /= np.linalg.norm(d)
        self.direction = d
        terms = IKTerms(stretch_weight=self.stretch_weight, stretch_effector=self.effector)
        active = list(ctx.rig.effector(self.effector).chain)
        targets = straight_targets(p, p + self.distance * d, TARGET_SPACING)
        return solve_keyframes(ctx, ([self.effector], active, terms), self.solvers, targets, d)


class Drag(_PlannedTraversal):
    """Drag the garment with ``effector`` through points just off a limb's joints."""

    kind = "drag"

    def __init__(
        self,
        label: str,
        effector: str,
        along: list[str],
        offset: np.ndarray,
        max_seconds: float,
        solvers: SolverCache,
        offset_from: str | None = None,
        stop_short: float = 0.0,
    ) -> None:
        super().__init__(label, effector, max_seconds, solvers)
        self.stop_short = stop_short
        self.along = along
        self.offset = np.asarray(offset, dtype=float)
        self.offset_from = offset_from

    def limb_points(self, ctx: ActionContext, q: np.ndarray) -> list[np.ndarray]:
        """World points of the named joints (rig) or body points (scene)."""
        points = []
        for name in self.along:
            if name in ctx.rig.joint_names:
                points.append(ctx.kin.joint_anchor(q, name))
            elif name in ctx.world.body_points:
                points.append(ctx.world.body_point(name))
            else:
                names = [*ctx.rig.joint_names, *ctx.world.body_points]
                raise UnknownNameError("drag path node", name, names)
        return points

    def path_nodes(self, ctx: ActionContext, q: np.ndarray, offset: np.ndarray) -> list[np.ndarray]:
        """World points of the named joints or body points, plus the offset."""
        nodes = [point + offset for point in self.limb_points(ctx, q)]
        if self.stop_short > 0 and len(nodes) >= 2:
            # End short of the last joint (a sleeve pulled over the shoulder joint slips off
            # the arm's axis): back along the last segment.
            last = nodes[-1] - nodes[-2]
            nodes[-1] = nodes[-1] - self.stop_short * last / np.linalg.norm(last)
        return nodes

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        result = super().step(ctx, state)
        if result.status is not Status.RUNNING or self.offset_from is None:
            return result
        points = np.array(self.limb_points(ctx, state.q))
        measured = self.opening_short_of_shoulder(ctx, points)
        # A stop is a ramp, not a halt: judge where the effector will come to rest.
        path = ctx.backend.brake_path()
        p_now = ctx.kin.site_pose(ctx.last_command(), self.effector).p_world
        p_rest = ctx.kin.site_pose(path[-1], self.effector).p_world if len(path) else p_now
        braking = float(np.linalg.norm(p_rest - p_now))
        held = self.held_short_of_shoulder(p_rest, points)
        result.info["held_below_shoulder"] = round(held, 4)
        result.info["braking_distance"] = round(braking, 4)
        if measured is not None:
            result.info["opening_below_shoulder"] = round(measured, 4)
        settling = "settle_lag" in result.info  # the plan has ended: let the cloth catch up
        at_shoulder = measured is not None and measured - braking <= self.stop_short
        if at_shoulder or (held <= self.stop_short and not settling):
            # The opening is (or, once the cloth has caught up with the clamp, will be) at
            # the shoulder: stop here, not where the plan ends.
            return StepResult(None, Status.DONE, info=result.info, stop=True)
        return result

    def held_short_of_shoulder(self, p_effector: np.ndarray, points: np.ndarray) -> float:
        """How far below the shoulder the opening will be when it catches up [m].

        The opening trails the moving effector; at rest it sits the plan's offset from it
        again. This is the effector's point ``p_effector`` (where it comes to rest) less
        that offset, along the limb polyline ``points`` (shape (k, 3)).
        """
        p = p_effector - self.applied_offset
        seg = np.diff(points, axis=0)
        length = np.linalg.norm(seg, axis=1)
        t = np.einsum("ij,ij->i", p - points[:-1], seg) / np.maximum(length, 1e-9) ** 2
        t[:-1] = np.clip(t[:-1], 0.0, 1.0)
        t[-1] = max(t[-1], 0.0)  # the last segment runs on past the shoulder
        closest = points[:-1] + t[:, None] * seg
        k = int(np.argmin(np.linalg.norm(closest - p, axis=1)))
        return float(length.sum() - length[:k].sum() - t[k] * length[k])

    def opening_short_of_shoulder(self, ctx: ActionContext, points: np.ndarray) -> float | None:
        """How far below the shoulder the held opening crosses the limb's axis [m].

        ``points`` is the limb polyline (:meth:`limb_points`, shape (k, 3)). None when there
        is no fresh cloth view or the opening is not around the limb.
        """
        try:
            obs = ctx.cloth_observation()
        except StaleEstimateError:
            return None
        if obs is None or len(self.along) < 2:
            return None
        forearm = points[0] - points[1]
        tip = points[0] + HAND_LENGTH * forearm / max(np.linalg.norm(forearm), 1e-9)
        loop = ctx.world.garment.feature(self.offset_from).loop
        link = limb_link(obs.vertices[loop], [tip, *points])
        return -link.past_shoulder if link.linked else None

    def plan(self, ctx: ActionContext, state: JointState) -> list[np.ndarray]:
        q = ctx.last_command()
        p = ctx.kin.site_pose(q, self.effector).p_world
        offset = self.offset.copy()
        if self.offset_from is not None:
            # Keep the held feature where it is relative to the effector: the nodes are
            # limb points, and the effector rides that far from the feature's centre.
            obs = ctx.cloth_observation()
            if obs is None:
                raise IKError(f"{self.label}: offset_from needs a cloth observation")
            loop = ctx.world.garment.feature(self.offset_from).loop
            offset += p - obs.vertices[loop].mean(axis=0)
        self.applied_offset = offset
        nodes = self.path_nodes(ctx, state.q, np.zeros(3))
        axes = [nodes[min(k, len(nodes) - 1)] - nodes[max(k - 1, 0)] for k in range(len(nodes))]
        if len(nodes) >= 2:
            axes[0] = nodes[1] - nodes[0]  # the first leg runs to the wrist: the forearm's axis
        base, leg_axes = [], []
        start = p - offset  # the limb-side point the effector rides off now
        for node, axis in zip(nodes, axes):
            legs = straight_targets(start, node, TARGET_SPACING)
            base += legs
            leg_axes += [axis / max(np.linalg.norm(axis), 1e-9)] * len(legs)
            start = node
        return self._solve_turning(ctx, base, leg_axes, offset)

    def _solve_turning(
        self,
        ctx: ActionContext,
        limb_points: list[np.ndarray],
        axes: list[np.ndarray],
        offset: np.ndarray,
    ) -> list[np.ndarray]:
        """Keyframes riding ``offset`` off each limb point, turned about the limb if need be.

        A held rim point that would pass out of the effector's reach (the far side of
        the dressed arm, beyond its shoulder) is carried around the limb instead: the
        offset turns about the limb's axis (its along-limb part unchanged, so the clamp
        still leads the rim) by the smallest angle, from the last turn, that reaches.
        The turn stays where it was for the next target, so the rim is not twisted back
        and forth. A target no turn reaches is skipped, as in :func:`solve_keyframes`.
        """
        solver = self.solvers.get([self.effector], list(ctx.rig.effector(self.effector).chain),
                                  IKTerms())  # fmt: skip
        q = ctx.last_command()
        keyframes: list[np.ndarray] = []
        self.turns: list[float] = []
        turn = 0.0
        first_miss = ""
        for i, (point, axis) in enumerate(zip(limb_points, axes)):
            angles = TURN_ANGLES if np.linalg.norm(axis) > 0.5 else (0,)  # no axis: no turn
            for angle in sorted(angles, key=lambda a: (abs(a - turn), abs(a))):
                target = point + rotate_about(offset, axis, np.radians(angle))
                result, why = solve_target(ctx, solver, target, q)
                if result is not None:
                    break
                first_miss = first_miss or f"keyframe {i + 1}/{len(limb_points)}: {why}"
            if result is None:
                log.info("drag skips target %d/%d at every turn of its offset", i + 1,
                         len(limb_points))  # fmt: skip
                continue
            if angle != turn:
                log.info("drag target %d/%d: the offset turns %+.0f deg about the limb", i + 1,
                         len(limb_points), angle)  # fmt: skip
            turn = angle
            q = result.q
            keyframes.append(q)
            self.turns.append(angle)
        if not keyframes:
            raise IKError(first_miss or "no targets")
        return keyframes
