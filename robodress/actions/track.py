"""Tracking: move to named poses along a collision-free path (the seed's tracking action).

When the current pose is off the reference, the seed first plans an RRT path to it;
here every leg between keyframes is planned, so the move never cuts through the body.
"""

from __future__ import annotations

import logging

import numpy as np

from robodress.actions.base import ActionContext, ActionPrimitive, Status, StepResult
from robodress.actions.follow import TrajectoryFollower, plan_through
from robodress.errors import PlanningError
from robodress.hal.base import JointState

log = logging.getLogger(__name__)


class Track(ActionPrimitive):
    """Move through named poses (each a full joint vector) along a planned path."""

    kind = "track"

    def __init__(
        self, label: str, poses: list[np.ndarray], joints: np.ndarray, optional: bool = False
    ) -> None:
        super().__init__(label)
        self.poses = poses
        self.joints = joints
        self.optional = optional
        self.skipped = ""
        self._follower: TrajectoryFollower | None = None

    def start(self, ctx: ActionContext, state: JointState) -> None:
        super().start(ctx, state)
        try:
            follower, path = plan_through(ctx, self.poses, self.joints)
        except PlanningError as exc:
            if not self.optional:
                raise
            self.skipped = str(exc)
            log.warning("%s: optional move skipped: %s", self.label, exc)
            return
        self.planned_nodes = path.nodes
        self._follower = follower

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        if self.skipped:
            return StepResult(None, Status.DONE, info={"skipped": self.skipped})
        if self._follower is None:
            raise PlanningError("not_started", f"{self.label}: step() before start()")
        return self._follower.step(ctx, state)

    def stop_target(self, ctx: ActionContext) -> np.ndarray | None:
        """Brake along the planned trajectory (see :meth:`TrajectoryFollower.brake_target`)."""
        return None if self._follower is None else self._follower.brake_target(ctx)
