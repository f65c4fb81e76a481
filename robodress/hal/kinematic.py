"""The reference backend: commands are applied exactly at the next tick.

It has no physics and no hardware, so the HAL contract suite can assert exact
behaviour, and planners and controllers can be tested fast. An optional
scripted cloth gives a cloth observation: a callable from (time [s], q) to
vertex positions (n, 3), with fixed faces.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robodress.hal.base import Backend, ClothObservation, JointState
from robodress.model.rig import RigModel

ScriptedCloth = Callable[[float, np.ndarray], np.ndarray]


class KinematicBackend(Backend):
    """Commands become the measured state at the next tick; time is simulated.

    Args:
        rig: The rig.
        q_start: Start pose (the rig's ``home`` by default).
        cloth: Optional scripted cloth (callable (t, q) -> vertices) and its faces.
        speed_scale: See :class:`Backend`.
    """

    name = "kinematic"

    def __init__(
        self,
        rig: RigModel,
        q_start: np.ndarray | None = None,
        cloth: tuple[ScriptedCloth, np.ndarray] | None = None,
        speed_scale: float = 1.0,
        lag_bound: float | None = None,
    ) -> None:
        super().__init__(rig, speed_scale, lag_bound)
        self._q0 = rig.home.copy() if q_start is None else np.asarray(q_start, float).copy()
        self._cloth = cloth
        self.grips: dict[str, str] = {}
        self.commands: list[np.ndarray] = []

    def _connect(self) -> None:
        self._q = self._q0.copy()
        self._qd = np.zeros_like(self._q)
        self._pending = self._q.copy()
        self._t = 0.0

    def _close(self) -> None:
        pass

    def _read_state(self) -> JointState:
        return JointState(self._q.copy(), self._qd.copy(), self._t)

    def _write_positions(self, q: np.ndarray) -> None:
        self._pending = q.copy()
        self.commands.append(q.copy())

    def _wait_for_tick(self) -> float:
        dt = self.control_dt
        self._qd = (self._pending - self._q) / dt
        self._q = self._pending.copy()
        self._t += dt
        return self._t

    def _cloth_observation(self) -> ClothObservation | None:
        if self._cloth is None:
            return None
        fn, faces = self._cloth
        return ClothObservation(np.asarray(fn(self._t, self._q)), faces, self._t, "scripted")

    def _grip(self, effector: str, feature: str) -> None:
        self.grips[effector] = feature

    def _release(self, effector: str) -> None:
        self.grips.pop(effector, None)
