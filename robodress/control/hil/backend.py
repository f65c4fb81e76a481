"""The Dynamixel backend of a session: shadow check, keep-alive, bus lock, twin in lockstep."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robodress.control.hil.shadow import ShadowCheck
from robodress.errors import RobodressError, SafetyError
from robodress.hal.base import Backend, ClothObservation, CommandReport, JointState
from robodress.hal.dynamixel.backend import DynamixelBackend
from robodress.hal.dynamixel.config import HardwareConfig
from robodress.model import RigModel
from robodress.safety import ClampResult

log = logging.getLogger(__name__)


class HilBackend(DynamixelBackend):
    """:class:`DynamixelBackend` with the shadow check, a keep-alive and a bus lock.

    Args:
        rig: The rig.
        config: The validated hardware config.
        shadow: The pose check run before every write.
        keepalive: Start the keep-alive thread at connect.
        **kwargs: Passed to :class:`DynamixelBackend` (``bus``, ``speed_scale``, ...).
    """

    def __init__(
        self,
        rig: RigModel,
        config: HardwareConfig,
        shadow: ShadowCheck,
        keepalive: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(rig, config, **kwargs)
        self.shadow = shadow
        self.keepalive = keepalive
        self.keepalive_cycles = 0
        self.keepalive_error: RobodressError | None = None
        self._lock = threading.RLock()
        self._last_bus = 0.0
        self._quit = threading.Event()
        self._thread: threading.Thread | None = None
        self.twin: Backend | None = None
        self._t_attach = self._twin0 = 0.0
        self._contact_floor: float | None = None

    # --- leaving a rest pose in contact ----------------------------------------------------
    def leave_contact(self, q_rest: np.ndarray) -> None:
        """Accept writes in contact while they never lower the clearance below ``q_rest``'s.

        For a session that starts where the arms rest touching the torso: each write may
        overlap beyond the shadow's tolerance only if its clearance is no lower than every
        earlier one's (the rig moves out of contact, never deeper); the first write
        within the tolerance ends this mode and the shadow's rule applies again.
        """
        self._contact_floor = self.shadow.clearance(q_rest)[0]

    # --- the twin in lockstep --------------------------------------------------------------
    def attach_twin(self, twin: Backend) -> None:
        """Follow the session with ``twin`` (connected) from now on.

        The twin gets every command written, steps one control period per tick and
        supplies the cloth; state stamps then run at its pace.
        """
        with self._lock:
            self._t_attach = super().read_state().stamp
            self._twin0 = twin.read_state().stamp
            self.twin = twin

    def _stamp(self, hw_stamp: float) -> float:
        if self.twin is None:
            return hw_stamp
        return self._t_attach + self.twin.read_state().stamp - self._twin0

    def _cloth_observation(self) -> ClothObservation | None:
        return self.twin.cloth_observation() if self.twin is not None else None

    # --- the shadow ------------------------------------------------------------------------
    def _write_positions(self, q: np.ndarray) -> None:
        try:
            self._check_shadow(q)
        except SafetyError:
            self._unsend()  # the last command stays the last pose written
            raise
        super()._write_positions(q)
        if self.twin is not None:
            self.twin.send_positions(q)

    def _check_shadow(self, q: np.ndarray) -> None:
        floor = self._contact_floor
        if floor is None:
            self.shadow.check(q)
            return
        gap, parts = self.shadow.clearance(q)
        if gap >= -self.shadow.tolerance:
            self._contact_floor = None  # out of contact: the shadow's rule from now on
            self.shadow.check(q)
        elif gap < floor - 1e-6:
            self.shadow.refusals += 1
            raise SafetyError(
                f"shadow: leaving the rest pose, the commanded pose lowers the clearance of "
                f"{parts} to {1e3 * gap:.2f} mm (from {1e3 * floor:.2f} mm); not sent"
            )
        else:
            self.shadow.checks += 1
            self._contact_floor = max(floor, gap)

    # --- one thread at a time on the bus ---------------------------------------------------
    def _locked(self, fn: Callable[..., Any], *args: Any) -> Any:
        with self._lock:
            try:
                return fn(*args)
            finally:
                self._last_bus = time.monotonic()

    def connect(self) -> None:
        self._locked(super().connect)
        if self.keepalive and self._thread is None:
            self._quit.clear()
            self._thread = threading.Thread(
                target=self._keep_alive, daemon=True, name="hil-keepalive"
            )
            self._thread.start()

    def close(self) -> None:
        self._quit.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._locked(super().close)

    def read_state(self) -> JointState:
        s = self._locked(super().read_state)
        return s if self.twin is None else JointState(s.q, s.qd, self._stamp(s.stamp))

    def _command(self, q_target: np.ndarray, run: Callable[[], ClampResult]) -> CommandReport:
        return self._locked(super()._command, q_target, run)

    def wait_for_tick(self) -> float:
        t = self._locked(super().wait_for_tick)
        if self.twin is None:
            return t
        self.twin.wait_for_tick()  # outside the lock: the keep-alive feeds the servos meanwhile
        return self._stamp(t)

    def grip(self, effector: str, feature: str) -> None:
        self._locked(super().grip, effector, feature)
        if self.twin is not None:
            self.twin.grip(effector, feature)

    def release(self, effector: str) -> None:
        self._locked(super().release, effector)
        if self.twin is not None:
            self.twin.release(effector)

    def safe_stop(self) -> None:
        self._locked(super().safe_stop)
        if self.twin is not None:
            self.twin.safe_stop()

    def _keep_alive(self) -> None:
        """While nobody else uses the bus for 1.5 periods: rewrite the last goal.

        The goal was checked and written already, so holding it is safe; the Sync Write
        needs no reply, so a busy Python thread (a path being planned) cannot make it
        fail the way a state read with its tight timeout would.
        """
        period = self.control_dt
        while not self._quit.wait(period):
            if time.monotonic() - self._last_bus < 1.5 * period:
                continue
            if not self._lock.acquire(timeout=period):
                continue
            try:
                if self.connected and self.stop_report is None and self._last_written is not None:
                    self._write_goal(self._last_written)
                    self.keepalive_cycles += 1
            except RobodressError as exc:  # the port is gone: the next cycle raises it
                self.keepalive_error = exc
                log.error("keep-alive: %s", exc)
            finally:
                self._last_bus = time.monotonic()
                self._lock.release()
