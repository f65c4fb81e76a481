"""Approach: move the effector above and outside a garment opening, found on the cloth.

The pre-alignment pose of the seed's jacket example is a keyframe of the reference
motion; with real cloth the opening is never quite where a fixed pose expects it. This
action looks at the cloth once at its start: the opening's centroid and outward normal
(the best-fit plane of its loop, turned away from the interior target ring), then
solves the collision-free IK for the effector ``distance`` outside the opening with its
axis pointing in, seeded from a named pose, plans a collision-free path there and
follows it. Measured in the twin: a fixed pose missed the opening on most 1000-vertex
sleeves, whose settled openings sit a few centimetres and degrees away.
"""

from __future__ import annotations

import numpy as np

from robodress.actions.base import ActionContext, ActionPrimitive, Status, StepResult
from robodress.actions.follow import TrajectoryFollower, plan_through
from robodress.actions.solvers import SolverCache
from robodress.errors import IKError
from robodress.failures import Failure
from robodress.hal.base import JointState
from robodress.ik import IKRequest, IKTerms

APPROACH_TOLERANCE = 0.03  # [m] how far the approach pose may end from its target


def opening_frame(
    vertices: np.ndarray, loop: np.ndarray, inner: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Centroid [m] and outward unit normal of an opening's loop.

    ``inner`` are the vertices of a loop inside the garment (the target ring): the
    normal is turned away from them.
    """
    pts = vertices[loop]
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c)
    n = vt[2]
    if np.dot(vertices[inner].mean(axis=0) - c, n) > 0:
        n = -n
    return c, n


class Approach(ActionPrimitive):
    """Go to ``distance`` outside the opening ``feature``, the effector's axis pointing in."""

    kind = "approach"

    def __init__(
        self,
        label: str,
        effector: str,
        feature: str,
        target: str,
        distance: float,
        seed_pose: np.ndarray,
        solvers: SolverCache,
        orientation_weight: float = 1.0,
    ) -> None:
        super().__init__(label)
        self.effector = effector
        self.feature = feature
        self.target = target
        self.distance = distance
        self.seed_pose = seed_pose
        self.solvers = solvers
        self.orientation_weight = orientation_weight
        self._follower: TrajectoryFollower | None = None

    def start(self, ctx: ActionContext, state: JointState) -> None:
        super().start(ctx, state)
        obs = ctx.cloth_observation()
        if obs is None:
            raise IKError(f"{self.label}: approach needs a cloth observation")
        garment = ctx.world.garment
        c, n = opening_frame(
            obs.vertices, garment.feature(self.feature).loop, garment.feature(self.target).loop
        )
        goal = c + self.distance * n
        active = list(ctx.rig.effector(self.effector).chain)
        terms = IKTerms(
            joint_weight=0.1,
            orientation_weight=self.orientation_weight,
            orientation_effector=self.effector,
        )
        solver = self.solvers.get([self.effector], active, terms)
        q_n = ctx.last_command()
        seed = q_n.copy()
        seed[active] = self.seed_pose[active]
        result = solver.solve(
            IKRequest(
                targets=goal, q_n=q_n, q_ref=seed, box=None, direction=-n,
                obstacles=ctx.world.obstacle_rows(0.005), q_init=seed,
            )
        )  # fmt: skip
        if result.residual > APPROACH_TOLERANCE:
            raise IKError(
                f"{self.label}: the approach pose misses its target by {result.residual:.3f} m"
            )
        self.goal, self.normal = goal, n
        self._follower, _ = plan_through(ctx, [result.q], np.array(active))

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        if self._follower is None:
            return StepResult(None, Status.FAILED, Failure.PLANNING, "not planned")
        out = self._follower.step(ctx, state)
        out.info.update(approach_goal=self.goal, opening_normal=self.normal)
        return out

    def stop_target(self, ctx: ActionContext) -> np.ndarray | None:
        """Brake along the planned trajectory (see :meth:`TrajectoryFollower.brake_target`)."""
        return None if self._follower is None else self._follower.brake_target(ctx)
