"""The HAL contract every backend implements.

Units: joint positions [rad], velocities [rad/s], lengths [m], times [s].
Frames: everything is in the rig's world frame (the fixed torso's base), named
``*_world``; a camera's pose is ``T_world_camera``.

A backend is used as a context manager::

    with SimBackend(scene) as robot:          # connect() ... safe_stop(); close()
        state = robot.read_state()
        report = robot.send_positions(q)      # what was really commanded
        robot.wait_for_tick()

``send_positions`` always passes the target through the one safety filter
(:class:`robodress.safety.CommandFilter`) before the backend writes it, so no
backend can command a joint outside its limits or faster than its speed or
acceleration limit. The filter lives behind the backend: callers ask for
:meth:`Backend.last_command`, :meth:`Backend.hold` (one tick of a stop ramp),
:meth:`Backend.hold_at` (brake onto a pose and rest there) and
:meth:`Backend.set_speed_scale` (one speed scale for the filter, the trajectories
timed with :attr:`Backend.limits` and the metrics).
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from robodress.errors import HardwareError, SafetyError
from robodress.model.rig import RigModel
from robodress.safety import ClampResult, CommandBox, CommandFilter, JointLimits, brake_path

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JointState:
    """Measured joint state.

    Attributes:
        q: Positions [rad], shape (nq,), in the rig's joint order.
        qd: Velocities [rad/s], shape (nq,).
        stamp: Time of the measurement on the backend's clock [s] (sim time in the twin).
    """

    q: np.ndarray
    qd: np.ndarray
    stamp: float


@dataclass(frozen=True)
class ClothObservation:
    """The garment as a single-layer mesh in the world frame.

    Attributes:
        vertices: Positions [m], shape (n, 3), in the garment template's vertex order.
        faces: Triangles, shape (m, 3).
        stamp: Time the mesh describes [s] (backend clock).
        source: ``"sim"`` (ground truth), ``"camera"`` (estimated) or ``"scripted"``.
        confidence: Per-vertex confidence in [0, 1] (1 = observed), or None for ground truth.
    """

    vertices: np.ndarray
    faces: np.ndarray
    stamp: float
    source: str
    confidence: np.ndarray | None = None


@dataclass(frozen=True)
class CommandReport:
    """What :meth:`Backend.send_positions` really commanded.

    Attributes:
        q_commanded: The safe command that was written [rad], shape (nq,).
        q_target: The target that was asked for [rad], shape (nq,).
        clipped: Joints whose target the safety filter changed, shape (nq,) bool.
        held: True when the lag guard held the last command.
        reasons: What the safety filter did, one note per rule.
    """

    q_commanded: np.ndarray
    q_target: np.ndarray
    clipped: np.ndarray
    held: bool
    reasons: tuple[str, ...]


class Backend(ABC):
    """A rig the controller can drive: the twin, the hardware, or the reference backend.

    Subclasses implement the ``_``-prefixed hooks; the public methods add the
    safety filter, state checks and logging that every backend shares.

    Args:
        rig: The rig's kinematic model.
        speed_scale: Fraction of each joint's speed limit to allow, in (0, 1].
        lag_bound: Largest tolerated |measured - commanded| per joint [rad] before the
            lag guard holds, or None to disable it.
    """

    name: str = "backend"

    def __init__(
        self, rig: RigModel, speed_scale: float = 1.0, lag_bound: float | None = None
    ) -> None:
        self.rig = rig
        lag = None if lag_bound is None else np.full(rig.nq, float(lag_bound))
        self._filter = CommandFilter(JointLimits.from_rig(rig), rig.control_dt, lag, speed_scale)
        self._connected = False
        #: effector -> garment feature it holds (kept by :meth:`grip` and :meth:`release`;
        #: a session seeds it with the grips a task starts with).
        self.gripped: dict[str, str] = {}

    # --- lifecycle -----------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def control_dt(self) -> float:
        """Control period [s]."""
        return self.rig.control_dt

    @property
    def full_limits(self) -> JointLimits:
        """The joint limits at full speed (speed scale 1)."""
        return self._filter.full_limits

    @property
    def speed_scale(self) -> float:
        """The speed scale asked for (the filter ramps toward it), in (0, 1]."""
        return self._filter.target_scale

    @property
    def speed_scale_now(self) -> float:
        """The speed scale in force for the next command (during a ramp, between two)."""
        return self._filter.speed_scale

    @property
    def limits(self) -> JointLimits:
        """The limits at :attr:`speed_scale`: time trajectories and count metrics with these."""
        return self._filter.full_limits.scaled(self._filter.target_scale)

    @property
    def give_ways(self) -> int:
        """Joint-ticks where the filter's acceleration window gave way to a harder rule."""
        return self._filter.give_ways

    def connect(self) -> None:
        """Open the backend; the safety filter starts from the measured pose."""
        if self._connected:
            return
        self._connect()
        self._connected = True
        self._filter.reset(self._read_state().q)
        log.info("%s connected", self.name)

    def close(self) -> None:
        """Release the backend's resources (idempotent)."""
        if self._connected:
            self._connected = False
            self._close()
            log.info("%s closed", self.name)

    def __enter__(self) -> Backend:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if self._connected:
                self.safe_stop()
        finally:
            self.close()

    # --- the contract ----------------------------------------------------------------------
    def read_state(self) -> JointState:
        """The measured joint state."""
        self._require_connected()
        return self._read_state()

    def send_positions(self, q_target: np.ndarray, seek: bool = False) -> CommandReport:
        """Command joint positions (shape (nq,)) [rad] through the safety filter.

        Args:
            q_target: The target [rad].
            seek: Treat the target as a goal to rest on, however far: the command brakes
                ahead of it and stops on it (see :meth:`CommandFilter.apply`).

        Returns:
            What was really commanded.

        Raises:
            SafetyError: The target is malformed (wrong shape, NaN); nothing is sent.
        """
        self._require_connected()
        q_target = np.asarray(q_target, dtype=float)

        def run() -> ClampResult:
            q_meas = self._read_state().q if self._filter.lag_bound is not None else None
            return self._filter.apply(q_target, q_meas, seek=seek)

        return self._command(q_target, run)

    def hold(self) -> CommandReport:
        """One tick of a stop ramp: every joint slows within its acceleration limit.

        Call it every tick until :attr:`at_rest`; at rest it holds the last command.
        """
        self._require_connected()
        return self._command(self._filter.q_cmd, lambda: ClampResult(
            self._filter.hold(), np.zeros(self.rig.nq, bool), False))

    def hold_at(self, q: np.ndarray) -> CommandReport:
        """One tick toward ``q``, braking ahead so the command rests on it (then holds it)."""
        return self.send_positions(q, seek=True)

    def set_speed_scale(self, speed_scale: float) -> None:
        """Change the speed scale (in (0, 1]); the filter ramps it in over the next ticks."""
        self._filter.set_speed_scale(speed_scale)

    def last_command(self) -> np.ndarray:
        """The last safe command [rad], shape (nq,) (where the next speed window is centred)."""
        if self._filter.q_cmd is None:
            raise SafetyError(f"{self.name} has no command yet: connect it first")
        return self._filter.q_cmd.copy()

    @property
    def at_rest(self) -> bool:
        """The last command's velocity is zero."""
        return self._filter.at_rest

    def command_box(self) -> CommandBox:
        """The per-tick box of safe commands (the IK's bounds for the next tick)."""
        return self._filter.box()

    def brake_path(self) -> np.ndarray:
        """The commands a stop ramp from the last command would send, shape (m, nq)."""
        f = self._filter
        return brake_path(f.q_cmd, f.v_cmd, f.limits, f.dt)

    def _unsend(self) -> None:
        """For a subclass whose write of the last command failed: the one before is last again."""
        self._filter.undo()

    def _command(self, q_target: np.ndarray, run: Callable[[], ClampResult]) -> CommandReport:
        """Run the filter (``run``), write its command and report it."""
        result = run()
        if result.reasons:
            log.debug("%s: %s", self.name, "; ".join(result.reasons))
        self._write_positions(result.q)
        return CommandReport(result.q, q_target, result.clipped, result.held, result.reasons)

    def cloth_observation(self) -> ClothObservation | None:
        """The garment's current mesh, or None when this backend has no cloth source."""
        self._require_connected()
        return self._cloth_observation()

    def grip(self, effector: str, feature: str) -> None:
        """Close ``effector``'s gripper on the garment feature ``feature``."""
        self._require_connected()
        self.rig.effector(effector)
        self._grip(effector, feature)
        self.gripped[effector] = feature

    def release(self, effector: str) -> None:
        """Open ``effector``'s gripper; the garment no longer follows it."""
        self._require_connected()
        self.rig.effector(effector)
        self._release(effector)
        self.gripped.pop(effector, None)

    def wait_for_tick(self) -> float:
        """Block until the next control tick (the twin steps its physics); returns the time [s]."""
        self._require_connected()
        return self._wait_for_tick()

    def safe_stop(self) -> None:
        """Bring the rig to rest safely: hold the last command (the hardware may torque off)."""
        if not self._connected:
            return
        self._safe_stop(self._filter.stop())
        log.info("%s: safe stop", self.name)

    # --- hooks -----------------------------------------------------------------------------
    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...

    @abstractmethod
    def _read_state(self) -> JointState: ...

    @abstractmethod
    def _write_positions(self, q: np.ndarray) -> None: ...

    @abstractmethod
    def _wait_for_tick(self) -> float: ...

    def _cloth_observation(self) -> ClothObservation | None:
        return None

    def _grip(self, effector: str, feature: str) -> None:
        raise HardwareError(f"{self.name} has no gripper for {effector!r}")

    def _release(self, effector: str) -> None:
        raise HardwareError(f"{self.name} has no gripper for {effector!r}")

    def _safe_stop(self, q_hold: np.ndarray) -> None:
        self._write_positions(q_hold)

    def _require_connected(self) -> None:
        if not self._connected:
            raise SafetyError(f"{self.name} is not connected: use it as a context manager")
