"""Alignment: the seed's cloth-aware feedback controller, one IK step per tick.

Every tick: render the one-sided geodesic distance of the visible cloth into a
cube map around the effector and take the direction d of the smallest value (the
intermediate goal); target the effector at p_n + step * d; solve the
collision-free IK with the orientation term (the hand's axis along d) inside the
safety box (speed window), with the pose at the start of the alignment as the
reference. Done when the parent-joint-to-effector segment crosses the feature's
polygon and no cloth edge runs through the limb.

Every command is kept brakeable: an IK answer is sent only when the stop ramp from it
(:func:`robodress.safety.brake_path`) reduces no sphere clearance below contact; else
the tick brakes instead, along the ramp the last command was certified with. So when
the crossing test passes, or the IK finds no safe pose, the controller's stop ramp is
collision-free and alignment never stops dead.
"""

from __future__ import annotations

import time

import numpy as np

from robodress.actions.base import ActionContext, ActionPrimitive, Status, StepResult
from robodress.actions.solvers import SolverCache
from robodress.cloth import feature_crossed, pierced
from robodress.failures import Failure
from robodress.hal.base import JointState
from robodress.ik import IKRequest, IKTerms, NoSafePoseError
from robodress.perception.estimator import StaleEstimateError
from robodress.safety import brake_path


def limb_capsules(
    ctx: ActionContext, q: np.ndarray, effector: str
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """World capsules (p0, p1, radius) of the bodies that carry the effector's chain."""
    bodies = {ctx.rig.joints[j].body for j in ctx.rig.effector(effector).chain}
    return [(p0, p1, r) for body, p0, p1, r in ctx.kin.capsules_world(q) if body in bodies]


def brakeable(ctx: ActionContext, q: np.ndarray, q_n: np.ndarray) -> bool:
    """Whether the stop ramp from ``q`` (reached from ``q_n`` in one tick) stays clear.

    The ramp runs straight on along ``q - q_n`` (the filter brakes the joints together);
    it may not bring any sphere closer than contact, or than ``q`` itself already is.
    The limits asked for (not a faster scale still ramping down) give the longest ramp.
    """
    path = brake_path(q, (q - q_n) / ctx.dt, ctx.backend.limits, ctx.dt)
    if not len(path):
        return True
    obs = ctx.world.obstacles

    def clearance(p: np.ndarray) -> float:
        return ctx.kin.min_sphere_clearance(p, obs.centers, obs.radii)

    floor = min(clearance(q), 0.0)
    return all(clearance(p) >= floor for p in path)


class Align(ActionPrimitive):
    """Chase the visible cloth point nearest (geodesically) to ``target`` until through ``feature``.

    Args:
        label: Name in logs.
        effector: The effector that goes in (e.g. ``r_hand``).
        feature: The loop it must pass (e.g. ``armhole``): the success test.
        target: The interior loop that sources the geodesic (e.g. ``armhole_target``).
        step: Distance toward the goal per tick [m].
        timeout: Time budget [s]; then the action fails (``miss``, ``caught`` or ``pierced``).
        orientation_weight: Weight of E_orientation.
        solvers: The run's IK solver cache.
        tie_tolerance: Geodesic near-tie band of the goal direction [m] (see
            :func:`robodress.cloth.cubemap.pick_goal`); 0 is the seed's nearest point.
    """

    kind = "align"

    def __init__(
        self,
        label: str,
        effector: str,
        feature: str,
        target: str,
        step: float,
        timeout: float,
        orientation_weight: float,
        solvers: SolverCache,
        tie_tolerance: float = 0.0,
    ) -> None:
        super().__init__(label)
        self.tie_tolerance = tie_tolerance
        self.effector = effector
        self.feature = feature
        self.target = target
        self.step_size = step
        self.timeout = timeout
        self.orientation_weight = orientation_weight
        self.solvers = solvers
        self.ever_pierced = False
        self.crossed = False
        self.stops = 0
        self.stale_ticks = 0

    def start(self, ctx: ActionContext, state: JointState) -> None:
        super().start(ctx, state)
        eff = ctx.rig.effector(self.effector)
        self.active = list(eff.chain)
        terms = IKTerms(
            orientation_weight=self.orientation_weight, orientation_effector=self.effector
        )
        self.solver = self.solvers.get([self.effector], self.active, terms)
        self.goal = ctx.world.alignment_goal(self.target)
        self.loop = ctx.world.garment.feature(self.feature).loop
        self.q_ref = ctx.last_command()
        self.last_dir: np.ndarray | None = None

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        try:
            obs = ctx.cloth_observation()
        except StaleEstimateError as exc:
            # No fresh view of the cloth: hold still until one comes, within the budget.
            self.stale_ticks += 1
            if self.elapsed(state) >= self.timeout:
                return StepResult(None, Status.FAILED, Failure.MISS, f"cloth estimate stale: {exc}")
            return StepResult(None, info={"stale": str(exc)}, stop=True)
        if obs is None:
            return StepResult(
                None,
                Status.FAILED,
                Failure.MISS,
                "alignment needs a cloth observation; the backend has none",
            )
        eye = ctx.kin.site_pose(state.q, self.effector)
        t0 = time.perf_counter()
        pick = self.goal.pick(
            obs.vertices, eye.p_world, eye.R_world_site, tie_tolerance=self.tie_tolerance
        )
        pick_ms = (time.perf_counter() - t0) * 1e3
        info: dict = {"pick_ms": pick_ms}
        # Success test on the measured pose: wrist (parent joint) to hand centre.
        parent = ctx.kin.joint_anchor(state.q, ctx.rig.effector(self.effector).parent_joint)
        crossed = feature_crossed(obs.vertices[self.loop], parent, eye.p_world)
        through = pierced(
            obs.vertices, ctx.world.garment.edges, limb_capsules(ctx, state.q, self.effector)
        )
        self.ever_pierced |= through
        self.crossed |= crossed
        info.update(crossed=crossed, pierced=through)
        if crossed and not through:
            # The controller brakes to rest along the ramp certified with the last answer.
            return StepResult(None, Status.DONE, info=info, stop=True)
        if self.elapsed(state) >= self.timeout:
            failure = Failure.CAUGHT if self.crossed else Failure.MISS
            failure = Failure.PIERCED if through else failure
            reason = f"not aligned after {self.timeout:g} s"
            return StepResult(None, Status.FAILED, failure, reason, info)
        if pick is None:
            direction = self.last_dir
            info["goal_visible"] = False
            if direction is None:
                return StepResult(None, info=info)
        else:
            direction = pick.direction
            info.update(goal_value=pick.value, goal_dir=direction, goal_point=pick.point)
        self.last_dir = direction
        q_n = ctx.last_command()
        p_n = ctx.kin.site_pose(q_n, self.effector).p_world
        t0 = time.perf_counter()
        request = IKRequest(
            targets=p_n + self.step_size * direction,
            q_n=q_n,
            q_ref=self.q_ref,
            box=ctx.backend.command_box(),
            direction=direction,
            obstacles=ctx.world.obstacle_rows(),
        )
        try:
            result = self.solver.solve(request)
        except NoSafePoseError as exc:
            # The speed window cannot brake before a collision: stop where we are.
            info.update(ik_status="stopped", ik_reason=str(exc))
            self.stops += 1
            return StepResult(None, info=info, stop=True)
        info.update(
            ik_ms=(time.perf_counter() - t0) * 1e3, reached=result.reached, ik_status=result.status
        )
        if not brakeable(ctx, result.q, q_n):
            # Its stop ramp would run into contact: brake on the certified one instead.
            info["ik_status"] = "unbrakeable"
            self.stops += 1
            return StepResult(None, info=info, stop=True)
        return StepResult(result.q, info=info)
