"""Grip, release and idle: the seed's simple actions."""

from __future__ import annotations

from robodress.actions.base import ActionContext, ActionPrimitive, Status, StepResult
from robodress.hal.base import JointState


class Grip(ActionPrimitive):
    """Close an effector's gripper on a garment feature (the feature then follows it)."""

    kind = "grip"

    def __init__(self, label: str, effector: str, feature: str) -> None:
        super().__init__(label)
        self.effector = effector
        self.feature = feature

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        ctx.backend.grip(self.effector, self.feature)
        return StepResult(None, Status.DONE, info={"grip": f"{self.effector}:{self.feature}"})


class Release(ActionPrimitive):
    """Open an effector's gripper: the garment no longer follows it."""

    kind = "release"

    def __init__(self, label: str, effector: str) -> None:
        super().__init__(label)
        self.effector = effector

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        ctx.backend.release(self.effector)
        return StepResult(None, Status.DONE, info={"release": self.effector})


class Idle(ActionPrimitive):
    """Hold still for a while, e.g. for the cloth to settle."""

    kind = "idle"

    def __init__(self, label: str, seconds: float) -> None:
        super().__init__(label)
        self.seconds = seconds

    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        done = self.elapsed(state) >= self.seconds - 1e-9
        return StepResult(None, Status.DONE if done else Status.RUNNING)
