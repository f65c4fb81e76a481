"""Tracking: move to named poses along a collision-free path (the seed's tracking action).

When the current pose is off the reference, the seed first plans an RRT path to it;
here every leg between keyframes is planned, so the move never cuts through the body.
"""

from __future__ import annotations

import numpy as np

from robodress.actions.base import ActionContext, ActionPrimitive, StepResult
from robodress.actions.follow import TrajectoryFollower, plan_through
from robodress.errors import PlanningError
from robodress.hal.base import JointState


class Track(ActionPrimitive):
    """Move through named poses (each a full joint vector) along a planned path."""

    kind = "track"

    def __init__(self, label: str, poses: list[np.ndarray], joints: np.ndarray) -> None:
        super().__init__(label)
        self.poses = poses
        self.joints = joints
        self._follower: TrajectoryFollower | None = None

    def start(self, ctx: ActionContext, state: JointState) -> None:
        super().start(ctx, state)
        trajectory, path = plan_through(ctx, self.poses, self.joints)
        self.planned_nodes = path.nodes
        self._follower = TrajectoryFollower(trajectory)

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        if self._follower is None:
            raise PlanningError("not_started", f"{self.label}: step() before start()")
        return self._follower.step(ctx, state)
