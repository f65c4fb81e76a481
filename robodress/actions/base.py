"""What every action primitive shares: the context it runs in and what a tick returns.

An action is started once, then stepped every control tick until it is done or
fails. It returns a joint target (or None to hold) and a few numbers for the log;
the controller passes the target through the safety filter and the HAL. Actions
talk to :class:`robodress.hal.base.Backend` only, never to a concrete backend.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from robodress.failures import Failure
from robodress.hal.base import Backend, ClothObservation, JointState
from robodress.model import MujocoKinematics, RigModel


class Status(Enum):
    """Where an action stands after a tick."""

    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


@dataclass
class StepResult:
    """One tick of an action.

    Attributes:
        q_target: Joint target for the whole rig [rad], shape (nq,), or None to hold
            (brake to rest and stay there).
        status: RUNNING, DONE or FAILED.
        failure: The failure class when FAILED.
        reason: Human-readable reason for a failure.
        info: Numbers for the tick log (JSON-serialisable).
        stop: Brake this tick instead of following a target (one tick of the stop ramp,
            inside the acceleration limits); the controller brakes on to rest when the
            action ends. Used when continuing the motion would break a harder rule; the
            actions keep their commands brakeable, so the ramp stays collision-free.
    """

    q_target: np.ndarray | None
    status: Status = Status.RUNNING
    failure: Failure | None = None
    reason: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    stop: bool = False


@dataclass
class ActionContext:
    """What actions may use.

    Attributes:
        backend: The connected HAL backend.
        rig: The rig's model.
        kin: Numeric FK (owns its own MjData).
        world: Scene knowledge the controller gathered (garment geometry, body points,
            obstacle spheres); see :class:`robodress.control.world.World`.
        rng: Random generator for planners.
        cloth: Where alignment's cloth mesh comes from: a callable giving the current
            estimate (the perception layer's, with ``cloth_source: camera``), or None for
            the backend's own observation (ground truth in the twin).
    """

    backend: Backend
    rig: RigModel
    kin: MujocoKinematics
    world: Any
    rng: np.random.Generator
    cloth: Callable[[], ClothObservation | None] | None = None

    @property
    def dt(self) -> float:
        return self.backend.control_dt

    def cloth_observation(self) -> ClothObservation | None:
        """The cloth mesh actions should use now (estimated or the backend's)."""
        if self.cloth is not None:
            return self.cloth()
        return self.backend.cloth_observation()

    def last_command(self) -> np.ndarray:
        """The last safe command (where the next tick's speed window is centred) [rad]."""
        return self.backend.last_command()


class ActionPrimitive(ABC):
    """A dressing action: started once, then stepped each tick."""

    kind: str = "action"

    def __init__(self, label: str) -> None:
        self.label = label
        self.t_start = 0.0

    def start(self, ctx: ActionContext, state: JointState) -> None:
        """Called on the first tick of the action (plan here)."""
        self.t_start = state.stamp

    @abstractmethod
    def step(self, ctx: ActionContext, state: JointState) -> StepResult:
        """One control tick: return a target and the action's status."""

    def stop_target(self, ctx: ActionContext) -> np.ndarray | None:
        """The next command of this action's own stop ramp, or None for the backend's.

        The controller asks for it every tick of a stop (a failure, the operator's stop,
        the end at ``max_seconds``). The backend's ramp (:meth:`Backend.hold`) runs on
        along the last step; an action whose path bends (a planned trajectory) brakes
        along that path instead, so the stop stays where the plan was certified.
        """
        return None

    def elapsed(self, state: JointState) -> float:
        return state.stamp - self.t_start
