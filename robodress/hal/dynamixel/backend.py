"""The HAL on Dynamixel X-series servos (Protocol 2.0) through dynamixel-sdk.

One control cycle is one group read of the state at the tick (in
:meth:`~robodress.hal.base.Backend.wait_for_tick`, retried within the tick while
time allows) and one Sync Write of the goals (``send_positions``). Every goal
passes the rig's command filter (:mod:`robodress.safety`) with the config's
limits; :class:`~robodress.hal.dynamixel.safety_layer.SafetyLayer` blocks writes
after a failed or stale read and stops the rig on faults. A stop latches until
:meth:`DynamixelBackend.reboot` or a new connection. The backend never falls back
to anything else: a failure is raised.

The connect sequence (:mod:`~robodress.hal.dynamixel.connect_sequence`; nothing
is written before every servo has answered with the configured model and no
hardware error): EEPROM (Operating Mode, Return Delay Time, Drive Mode, Homing
Offset, position limits in position mode) only where it differs and only with
torque off; Status Return Level, Bus Watchdog cleared, Profile Velocity /
Acceleration from the rig's limits, indirect addresses of the state block; the
first state read; goal = present; torque on; Bus Watchdog armed.

The per-cycle path is kept lean (it runs at the control rate on a shared core):
the state arrives as one integer array, conversions use per-servo constants
computed once, the goals leave through a Sync Write packet patched in place, and
the telemetry is built only when someone looks at it.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robodress.errors import HardwareError, SafetyError
from robodress.hal.base import Backend, CommandReport, JointState
from robodress.hal.dynamixel.bus import DynamixelBus, GoalSyncWrite
from robodress.hal.dynamixel.config import HardwareConfig
from robodress.hal.dynamixel.connect_sequence import (
    check_servos,
    check_start_pose,
    configure_servo,
    switch_on,
    use_fast_sync_read,
)
from robodress.hal.dynamixel.registers import Register
from robodress.hal.dynamixel.safety_layer import (
    ReadOutcome,
    SafetyLayer,
    SafetyLimits,
    ServoFaultError,
    ServoInfo,
    StopReport,
)
from robodress.hal.dynamixel.state_block import StateLayout, plan_state_layout
from robodress.hal.dynamixel.state_reader import StateReader
from robodress.model.rig import RigModel
from robodress.safety import ClampResult, CommandFilter, JointLimits, seek_velocity

log = logging.getLogger(__name__)

#: How far outside its limits a joint may be at connect [rad] (else connect refuses).
START_TOLERANCE = 0.05


@dataclass(frozen=True)
class BusEvent:
    """Something the backend noticed.

    ``kind`` is ``unresponsive``, ``stop``, ``warning``, ``reboot`` or ``rearm``.
    """

    time: float
    kind: str
    ids: tuple[int, ...]
    detail: str


@dataclass(frozen=True)
class Telemetry:
    """The last read's servo measurements, shape (nq,) each, in q order.

    Attributes:
        current: Present Current (or Load) [raw units of each model].
        temperature: Present Temperature [C].
        voltage: Present Input Voltage [V].
        tick: Realtime Tick [ms, modulo 32768].
        hardware_error: Hardware Error Status.
        bus_watchdog: Bus Watchdog register [20 ms units; -1: tripped].
    """

    current: np.ndarray
    temperature: np.ndarray
    voltage: np.ndarray
    tick: np.ndarray
    hardware_error: np.ndarray
    bus_watchdog: np.ndarray


class DynamixelBackend(Backend):
    """Dynamixel servos behind the HAL contract (see the module docstring).

    Args:
        rig: The rig's model.
        config: The validated hardware config (see ``config.load_hw_config``).
        bus: The bus to use (a :class:`DynamixelBus` on ``config.port`` when None).
        speed_scale: Fraction of each joint's speed limit, in (0, 1].
        lag_bound: See :class:`~robodress.hal.base.Backend`.
        clock: Monotonic clock [s].
        sleep: Sleep function [s].
    """

    name = "dynamixel"

    def __init__(
        self,
        rig: RigModel,
        config: HardwareConfig,
        bus: DynamixelBus | None = None,
        speed_scale: float = 1.0,
        lag_bound: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        super().__init__(rig, speed_scale, lag_bound)
        self.config = config
        self._dt = 1.0 / (config.file.control_rate_hz or rig.control_rate_hz)
        q_min, q_max = config.limits()
        full = self.full_limits
        self._filter = CommandFilter(
            JointLimits(np.maximum(full.q_min, q_min), np.minimum(full.q_max, q_max),
                        full.v_max, full.a_max),
            self._dt, self._filter.lag_bound, speed_scale)
        s = config.safety
        self.bus = bus or DynamixelBus(config.file.port, config.file.baud, config.file.latency_ms)
        self.ids = config.ids
        self.tick_map = config.tick_map()
        self._tables = {j.dxl_id: j.table for j in config.joints}
        self._info = [ServoInfo(j.dxl_id, j.joint, j.table.model) for j in config.joints]
        self.safety = SafetyLayer(self._info, SafetyLimits(
            s.max_failed_cycles, s.temperature_warn_c, s.temperature_stop_c,
            s.voltage_min_v, s.voltage_max_v, s.voltage_warn_margin_v), self._dt)
        self._clock, self._sleep = clock, sleep
        self.events: list[BusEvent] = []
        #: Transactions of the recent cycles whose first state read failed (StateReader.trace).
        self.bus_trace: deque[dict] = deque(maxlen=500)
        self._latencies_ms: deque[float] = deque(maxlen=100)  # group read reply times
        self.fast_sync_read = False
        self.layout: StateLayout | None = None
        self._reader: StateReader | None = None
        self._goals: GoalSyncWrite | None = None
        self._state: JointState | None = None
        self._raw_position = np.zeros(len(self.ids), dtype=np.int64)
        self._tel_values: np.ndarray | None = None
        self._telemetry: Telemetry | None = None
        tm = self.tick_map  # per-servo constants of the conversions, computed once
        self._tick_zero = tm.zero_ticks + tm.offset_ticks
        self._rad_per_tick = tm.rad_per_tick
        self._direction = tm.direction
        self._q_per_tick = tm.direction * tm.rad_per_tick
        self._qd_per_unit = tm.direction * tm.velocity_unit
        self._last_read_attempt = -np.inf
        self._next_tick = 0.0
        self._last_written: np.ndarray | None = None
        self._stop_done = False
        self._gripper_target: float | None = None

    @property
    def control_dt(self) -> float:
        """Control period [s] (the config's rate, else the rig's)."""
        return self._dt

    @property
    def last_tick(self) -> float:
        """Time of the latest control tick [s, monotonic] (its state read followed it)."""
        return self._next_tick - self._dt

    # --- connect ---------------------------------------------------------------------------
    def _connect(self) -> None:
        self.bus.open()
        try:
            self._setup()
        except BaseException:
            self.bus.close()
            raise

    def _setup(self) -> None:
        bus, cfg = self.bus, self.config.file
        infos = check_servos(bus, self.config, self._clock())
        self.fast_sync_read = use_fast_sync_read(cfg.fast_sync_read, infos)
        self.layout = plan_state_layout([j.table for j in self.config.joints], cfg.state_read)
        for k, j in enumerate(self.config.joints):
            configure_servo(bus, cfg, j, k, self.limits, self.tick_map, self.layout)
        bus.return_delay_s = cfg.return_delay_us * 1e-6
        table = self.config.joints[0].table
        self._reader = StateReader(bus, self.ids, self.layout, self.fast_sync_read,
                                   self.config.safety.read_retries, self._dt, self._clock,
                                   table.spec(Register.HARDWARE_ERROR_STATUS).address,
                                   self.bus_trace, self._latencies_ms)
        self._goals = bus.goal_writer(self._goal_address(), 4, self.ids)
        c = self.layout.columns
        self._cols = tuple(c[name] for name in (
            "position", "velocity", "hardware_error", "temperature", "voltage", "bus_watchdog"))
        self.safety.clear()
        outcome = self._poll(self._clock() + 0.1, probe=False)
        self._last_read_attempt = self._clock()
        if not outcome.ok:
            raise HardwareError("the first state read failed; nothing was switched on")
        verdict = self.safety.on_read(outcome)
        if verdict.stop is not None:
            raise ServoFaultError(verdict.stop)
        check_start_pose(self._state.q, self.limits, self.rig.joint_names, START_TOLERANCE)
        switch_on(bus, self.config, self._raw_position)
        self._last_written = self._state.q.copy()
        self._stop_done = False
        self._next_tick = self._clock() + self._dt
        log.info("dynamixel: %d servos on %s (%s, %s state read)", len(self.ids),
                 bus.port.port_name,
                 "fast sync read" if self.fast_sync_read else "sync read", self.layout.mode)

    def _goal_address(self) -> int:
        return self.config.joints[0].table.spec(Register.GOAL_POSITION).address

    # --- the cycle's read ----------------------------------------------------------------
    def _poll(self, deadline: float, probe: bool = True) -> ReadOutcome:
        """One cycle's state read (retried within the tick), stored and judged.

        While the reply is on the wire, the command filter works out the next goal's box.
        """
        r = self._reader.read(deadline, probe, self._filter.prepare)
        for i in r.newly_silent:
            info = self._info[self.ids.index(i)]
            self._event("unresponsive", (i,), f"servo {i} ({info.joint}, {info.model}) "
                        "does not answer")
            log.error("servo %d (%s) does not answer", i, info.joint)
        ok = r.complete
        self._store(r.values, r.valid, r.started, ok)
        v = r.values
        _, _, c_hw, c_temp, c_volt, c_wd = self._cols
        return ReadOutcome(self._clock(), ok, r.valid, v[:, c_hw], v[:, c_temp],
                           v[:, c_volt] * 0.1, v[:, c_wd], r.alerts, r.unresponsive)

    def _store(self, values: np.ndarray, valid: np.ndarray, stamp: float, ok: bool) -> None:
        """Keep the read's fields (telemetry) and, when complete, the joint state."""
        if ok or self._tel_values is None:
            self._tel_values = values
        else:
            merged = self._tel_values.copy()
            merged[valid] = values[valid]
            self._tel_values = merged
        self._telemetry = None
        if not ok:
            return
        c_pos, c_vel = self._cols[:2]
        pos = values[:, c_pos]
        self._raw_position = pos
        self._state = JointState((pos - self._tick_zero) * self._q_per_tick,
                                 values[:, c_vel] * self._qd_per_unit, stamp)

    @property
    def telemetry(self) -> Telemetry | None:
        """The last read's servo measurements (the latest of each servo), or None."""
        if self._telemetry is None and self._tel_values is not None:
            v, c = self._tel_values, self.layout.columns
            self._telemetry = Telemetry(
                current=v[:, c["current"]].astype(float),
                temperature=v[:, c["temperature"]].astype(float),
                voltage=v[:, c["voltage"]] * 0.1,
                tick=v[:, c["tick"]].astype(float),
                hardware_error=v[:, c["hardware_error"]].astype(float),
                bus_watchdog=v[:, c["bus_watchdog"]].astype(float),
            )
        return self._telemetry

    def _cycle(self, deadline: float) -> None:
        """Read the state and act on the safety layer's verdict (raises on a new stop)."""
        self._last_read_attempt = self._clock()
        already = self.safety.stopped is not None
        try:
            outcome = self._poll(deadline)
        except HardwareError as exc:  # the port vanished: nothing can be sent any more
            report = StopReport(f"bus lost ({exc}); the Bus Watchdog stops the servos within "
                                f"{self.config.safety.watchdog_ms} ms", (), self._clock())
            self.safety.stopped = self.safety.stopped or report
            self._stop_done = True
            self._event("stop", (), str(report))
            raise ServoFaultError(report) from exc
        verdict = self.safety.on_read(outcome)
        for w in verdict.warnings:
            self._event("warning", (), w)
        if verdict.stop is not None and not already:
            self._fault_stop(verdict.stop, outcome)
            raise ServoFaultError(verdict.stop)

    def _fault_stop(self, report: StopReport, outcome: ReadOutcome) -> None:
        """Hold every servo where it is (or torque off), right after the read that saw it."""
        try:
            if self.config.safety.stop == "torque_off":
                self._torque_off_all()
            elif outcome.ok or self._last_written is None:
                self.bus.write_values(self._goals, self._raw_position)
            else:
                self._write_goal(self._last_written)
        except HardwareError as exc:
            log.error("dynamixel: the stop could not be sent: %s", exc)
        self._stop_done = True
        self._event("stop", tuple(f.servo.dxl_id for f in report.faults), str(report))
        log.error("dynamixel: safe stop: %s", report)

    def _torque_off_all(self) -> None:
        address = self.config.joints[0].table.spec(Register.TORQUE_ENABLE).address
        self.bus.sync_write(address, 1, {i: 0 for i in self.ids})

    def _event(self, kind: str, ids: tuple[int, ...], detail: str) -> None:
        self.events.append(BusEvent(self._clock(), kind, ids, detail))

    # --- the contract hooks ----------------------------------------------------------------
    def _read_state(self) -> JointState:
        if self._clock() - self._last_read_attempt > self._dt:
            self._cycle(self._clock() + self._dt)
        return self._state

    def _wait_for_tick(self) -> float:
        now = self._clock()
        if self._next_tick > now:
            self._sleep(self._next_tick - now)
            tick = self._next_tick
        else:
            tick = now
        self._next_tick = tick + self._dt
        self._cycle(tick + 0.9 * self._dt)
        return tick

    def _command(self, q_target: np.ndarray, run: Callable[[], ClampResult]) -> CommandReport:
        """Run the filter and write its command; refused when stopped.

        A failed or stale state read brakes the command instead (``held`` in the report):
        a moving goal ramps to rest inside the acceleration limits rather than stopping
        dead on the last goal; a goal at rest is not written again.

        Raises:
            ServoFaultError: The rig is stopped; recover with :meth:`reboot` or a reconnect.
        """
        if self.safety.stopped is not None:
            raise ServoFaultError(self.safety.stopped)
        if not self.safety.may_write(self._clock()):
            reason = self.safety.blocked_reason(self._clock())
            q_hold = self._filter.hold()
            if self._last_written is None or not np.array_equal(q_hold, self._last_written):
                try:  # a moving goal brakes; a goal at rest is simply not written again
                    self._write_positions(q_hold)
                except HardwareError as exc:  # the bus fails: the servos keep the last goal
                    log.error("dynamixel: a braking goal could not be sent: %s", exc)
            return CommandReport(q_hold, q_target, np.abs(q_hold - q_target) > 1e-12, True,
                                 (f"write blocked: {reason}; braking",))
        result = run()
        if result.reasons and log.isEnabledFor(logging.DEBUG):
            log.debug("%s: %s", self.name, "; ".join(result.reasons))
        self._write_positions(result.q)
        return CommandReport(result.q, q_target, result.clipped, result.held, result.reasons)

    def send_positions(self, q_target: np.ndarray, seek: bool = False) -> CommandReport:
        """Command joint positions through the safety filter; refused when stopped.

        A failed or stale state read brakes instead (``held`` in the report).

        Raises:
            SafetyError: Malformed target (nothing is sent).
            ServoFaultError: The rig is stopped; recover with :meth:`reboot` or a reconnect.
        """
        self._require_connected()
        q_target = np.array(q_target, dtype=float)
        if q_target.shape != (self.rig.nq,):
            raise SafetyError(f"target must have shape ({self.rig.nq},), got {q_target.shape}")
        if not np.isfinite(q_target).all():
            raise SafetyError(f"target is not finite: {q_target.tolist()}")
        if self._gripper_target is not None and self.config.file.gripper is not None:
            k = self.rig.joint_index(self.config.file.gripper.joint)
            q_target[k] = self._gripper_step(k)

        def run() -> ClampResult:
            q_meas = self._read_state().q if self._filter.lag_bound is not None else None
            return self._filter.apply(q_target, q_meas, seek=seek)

        return self._command(q_target, run)

    def _gripper_step(self, k: int) -> float:
        """Next gripper target [rad]: toward open/closed, braking ahead so it stops on it."""
        f = self._filter
        goal = f.q_cmd.copy()
        goal[k] = self._gripper_target
        return float(f.q_cmd[k] + seek_velocity(f.q_cmd, goal, self.limits, self._dt)[k] * self._dt)

    def _write_goal(self, q: np.ndarray) -> None:
        """One Sync Write of Goal Position for joint angles ``q`` [rad] (``TickMap.to_ticks``)."""
        centred = np.rint(q * self._direction / self._rad_per_tick)
        self.bus.write_values(self._goals, centred.astype(np.int64) + self._tick_zero)

    def _write_positions(self, q: np.ndarray) -> None:
        self._write_goal(q)
        self._last_written = q.copy()
        self._stop_done = False

    def _safe_stop(self, q_hold: np.ndarray) -> None:
        if self._stop_done:
            return
        try:
            if self.config.safety.stop == "torque_off":
                self._torque_off_all()
                self.safety.stopped = self.safety.stopped or StopReport(
                    "safe stop (torque off)", (), self._clock())
            else:
                self._write_goal(q_hold)
        except HardwareError as exc:
            log.error("dynamixel: the safe stop could not be sent: %s", exc)
        self._stop_done = True

    def _close(self) -> None:
        if not self._stop_done and self._last_written is not None:
            self._safe_stop(self._last_written)
        self.bus.close()

    def _grip(self, effector: str, feature: str) -> None:
        g = self.config.file.gripper
        if g is None or g.effector != effector:
            raise HardwareError(f"{effector!r} has no gripper servo in {self.config.path.name}")
        log.info("dynamixel: closing %s on %s", effector, feature)
        self._gripper_target = g.closed

    def _release(self, effector: str) -> None:
        g = self.config.file.gripper
        if g is None or g.effector != effector:
            raise HardwareError(f"{effector!r} has no gripper servo in {self.config.path.name}")
        self._gripper_target = g.open

    # --- recovery ------------------------------------------------------------------------
    @property
    def stop_report(self) -> StopReport | None:
        """Why the rig is stopped, or None."""
        return self.safety.stopped

    def rearm(self) -> None:
        """Recover from a Bus Watchdog trip without a reboot (torque stays on).

        A tripped servo stopped on its own and refuses goals until its Bus Watchdog is
        written 0. This runs the connect sequence again, which clears every servo's
        watchdog, sets goal = present, arms the watchdog and restarts the safety filter
        from the measured pose. A hardware error still needs :meth:`reboot`.

        Raises:
            ServoFaultError: A servo has a hardware error.
        """
        self._require_connected()
        faults = self.safety.stopped.faults if self.safety.stopped else ()
        tripped = tuple(f.servo.dxl_id for f in faults if f.kind == "watchdog")
        self._setup()
        self._filter.reset(self._state.q)
        self._event("rearm", tripped, f"Bus Watchdog cleared and re-armed on {list(self.ids)}")
        log.info("dynamixel: re-armed after a Bus Watchdog trip on %s", list(tripped))

    def reboot(self, ids: list[int] | None = None, boot_timeout: float = 2.0) -> None:
        """Reboot servos (default: those in the stop report, else all) and restart them.

        The only way back from a hardware error: the servos restart with RAM at power-on
        values, the connect sequence runs again (goal = present before torque on) and
        the safety filter restarts from the measured pose. Usable before
        :meth:`~robodress.hal.base.Backend.connect` too (then nothing is switched on).
        """
        report = self.safety.stopped
        if ids is None:
            ids = [f.servo.dxl_id for f in report.faults] if report and report.faults else self.ids
        was_open = self.bus.is_open
        self.bus.open()
        try:
            for i in ids:
                self.bus.reboot(i)
            end = self._clock() + boot_timeout
            for i in ids:
                while not self.bus.probe(i):
                    if self._clock() > end:
                        raise HardwareError(f"servo {i} did not come back after a reboot")
                    self._sleep(0.01)
            self._event("reboot", tuple(ids), f"rebooted {ids}")
            if self.connected:
                self._setup()
                self._filter.reset(self._state.q)
        finally:
            if not self.connected and not was_open:
                self.bus.close()
