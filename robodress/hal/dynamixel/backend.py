"""The HAL on Dynamixel X-series servos (Protocol 2.0) through dynamixel-sdk.

One control cycle is one group read of the state at the tick (in
:meth:`~robodress.hal.base.Backend.wait_for_tick`, retried within the tick while
time allows) and one Sync Write of the goals (``send_positions``). Every goal
passes the rig's command filter (:mod:`robodress.safety`) with the config's
limits; :class:`~robodress.hal.dynamixel.safety_layer.SafetyLayer` blocks writes
after a failed or stale read and stops the rig on faults. A stop latches until
:meth:`DynamixelBackend.reboot` or a new connection. The backend never falls back
to anything else: a failure is raised.

The connect sequence (nothing is written before every servo has answered with
the configured model and no hardware error): EEPROM (Operating Mode, Return
Delay Time, Drive Mode, Homing Offset, position limits in position mode) only
where it differs and only with torque off; Status Return Level, Bus Watchdog
cleared, Profile Velocity / Acceleration from the rig's limits, indirect
addresses of the state block; goal = present; torque on; Bus Watchdog armed.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robodress.errors import HardwareError, SafetyError
from robodress.hal.base import Backend, CommandReport, JointState
from robodress.hal.dynamixel.bus import DynamixelBus, GroupStateRead
from robodress.hal.dynamixel.config import HardwareConfig
from robodress.hal.dynamixel.registers import (
    FAST_SYNC_READ_MIN_FIRMWARE,
    OPERATING_MODES,
    PROFILE_ACCELERATION_UNIT,
    WATCHDOG_UNIT_S,
    Register,
    decode_hardware_error,
)
from robodress.hal.dynamixel.safety_layer import (
    ReadOutcome,
    SafetyLayer,
    SafetyLimits,
    ServoFault,
    ServoFaultError,
    ServoInfo,
    StopReport,
)
from robodress.hal.dynamixel.state_block import StateLayout, plan_state_layout
from robodress.hal.dynamixel.units import (
    pack,
    profile_acceleration_units,
    profile_velocity_units,
)
from robodress.model.rig import RigModel
from robodress.safety import CommandFilter, JointLimits, braking_speed

log = logging.getLogger(__name__)

#: How far outside its limits a joint may be at connect [rad] (else connect refuses).
START_TOLERANCE = 0.05


@dataclass(frozen=True)
class BusEvent:
    """Something the backend noticed: ``unresponsive``, ``stop``, ``warning``, ``reboot``."""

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
    """

    current: np.ndarray
    temperature: np.ndarray
    voltage: np.ndarray
    tick: np.ndarray
    hardware_error: np.ndarray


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
        self.limits = JointLimits(np.maximum(self.limits.q_min, q_min),
                                  np.minimum(self.limits.q_max, q_max),
                                  self.limits.v_max, self.limits.a_max)
        self.filter = CommandFilter(self.limits, self._dt, self.filter.lag_bound)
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
        self.telemetry: Telemetry | None = None
        self.fast_sync_read = False
        self.layout: StateLayout | None = None
        self._reader: GroupStateRead | None = None
        self._subset_readers: dict[tuple[int, ...], GroupStateRead] = {}
        self._state: JointState | None = None
        self._raw_position = np.zeros(len(self.ids), dtype=np.int64)
        self._last_read_attempt = -np.inf
        self._next_tick = 0.0
        self._last_written: np.ndarray | None = None
        self._stop_done = False
        self._unresponsive: set[int] = set()
        self._sampled: dict[int, tuple[float, int]] = {}  # id -> (host time [s], tick [ms])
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
        infos, missing = {}, []
        for j in self.config.joints:
            info = bus.ping(j.dxl_id)
            if info is None:
                missing.append(f"{j.dxl_id} ({j.joint})")
            else:
                infos[j.dxl_id] = info
        if missing:
            raise HardwareError(f"servos {', '.join(missing)} do not answer on {cfg.port} at "
                                f"{cfg.baud} baud: check power, wiring, ids and baud")
        for j in self.config.joints:
            if infos[j.dxl_id].model_number != j.table.number:
                found = infos[j.dxl_id].model or infos[j.dxl_id].model_number
                raise HardwareError(f"servo {j.dxl_id} ({j.joint}) is a {found}; "
                                    f"{self.config.path.name} says {j.table.model}")
        faults = []
        for j, info in zip(self.config.joints, self._info):
            bits = bus.read(j.dxl_id, j.table, Register.HARDWARE_ERROR_STATUS)
            if bits:
                faults.append(ServoFault(info, "hardware_error", bits, decode_hardware_error(bits)))
        if faults:
            raise ServoFaultError(StopReport(
                "hardware error at connect: clear it with DynamixelBackend.reboot()",
                tuple(faults), self._clock()))
        firmware_ok = all(i.firmware >= FAST_SYNC_READ_MIN_FIRMWARE for i in infos.values())
        self.fast_sync_read = cfg.fast_sync_read == "on" or (
            cfg.fast_sync_read == "auto" and firmware_ok)
        self.layout = plan_state_layout([j.table for j in self.config.joints], cfg.state_read)
        for j in self.config.joints:
            self._configure_servo(j)
        bus.return_delay_s = cfg.return_delay_us * 1e-6
        self._reader = bus.group_reader(self.layout.address, self.layout.size, self.ids,
                                        self.fast_sync_read)
        self._subset_readers.clear()
        self._sampled.clear()
        self.safety.clear()
        self._unresponsive.clear()
        now = self._clock()
        outcome = self._poll(now + 0.1, probe=False)
        self._last_read_attempt = self._clock()
        if not outcome.ok:
            raise HardwareError("the first state read failed; nothing was switched on")
        verdict = self.safety.on_read(outcome)
        if verdict.stop is not None:
            raise ServoFaultError(verdict.stop)
        self._check_start_pose()
        present = {i: int(t) for i, t in zip(self.ids, self._raw_position)}
        bus.sync_write(self._goal_address(), 4, present)
        for j in self.config.joints:
            bus.write(j.dxl_id, j.table, Register.TORQUE_ENABLE, 1)
        wd = max(1, round(self.config.safety.watchdog_ms * 1e-3 / WATCHDOG_UNIT_S))
        for j in self.config.joints:
            bus.write(j.dxl_id, j.table, Register.BUS_WATCHDOG, wd)
        self._last_written = self._state.q.copy()
        self._stop_done = False
        self._next_tick = self._clock() + self._dt
        log.info("dynamixel: %d servos on %s (%s, %s state read)", len(self.ids),
                 bus.port.port_name,
                 "fast sync read" if self.fast_sync_read else "sync read", self.layout.mode)

    def _configure_servo(self, j) -> None:  # noqa: ANN001 - ServoJoint
        bus, cfg, t, i = self.bus, self.config.file, j.table, j.dxl_id
        want = {
            Register.OPERATING_MODE: OPERATING_MODES[cfg.operating_mode],
            Register.RETURN_DELAY_TIME: cfg.return_delay_us // 2,
            Register.HOMING_OFFSET: j.homing_offset,
        }
        drive = bus.read(i, t, Register.DRIVE_MODE)
        want[Register.DRIVE_MODE] = drive & ~0b101  # normal direction, velocity-based profile
        k = self.ids.index(i)
        if cfg.operating_mode == "position":  # a second layer under the host's limits
            ends = [int(self.tick_map.to_ticks(lim)[k]) for lim in (self.limits.q_min,
                                                                    self.limits.q_max)]
            want[Register.MIN_POSITION_LIMIT], want[Register.MAX_POSITION_LIMIT] = sorted(ends)
        changes = {r: v for r, v in want.items() if bus.read(i, t, r) != v}
        if changes:
            if bus.read(i, t, Register.TORQUE_ENABLE):
                log.warning("servo %d (%s): torque off to change %s", i, j.joint,
                            [r.value for r in changes])
                bus.write(i, t, Register.TORQUE_ENABLE, 0)
            for r, v in changes.items():
                bus.write(i, t, r, v)
        bus.write(i, t, Register.STATUS_RETURN_LEVEL, 2)
        bus.write(i, t, Register.BUS_WATCHDOG, 0)  # clears a watchdog trip too
        vel = profile_velocity_units(self.limits.v_max[k:k + 1], t.velocity_unit)[0]
        acc = profile_acceleration_units(self.limits.a_max[k:k + 1], PROFILE_ACCELERATION_UNIT)[0]
        bus.write(i, t, Register.PROFILE_VELOCITY, int(vel))
        bus.write(i, t, Register.PROFILE_ACCELERATION, int(acc))
        if self.layout is not None and self.layout.mode == "indirect":
            first = self.layout.indirect[0][0]
            data = [b for _, target in self.layout.indirect for b in pack(target, 2)]
            bus.write_bytes(i, first, data)

    def _check_start_pose(self) -> None:
        q = self._state.q
        out = (q < self.limits.q_min - START_TOLERANCE) | (q > self.limits.q_max + START_TOLERANCE)
        if out.any():
            names = [f"{self.rig.joint_names[k]}={q[k]:.3f}" for k in np.flatnonzero(out)]
            raise HardwareError(f"joints outside their limits at connect: {names}; move them "
                                "into range by hand (torque is off) or check the calibration")

    def _goal_address(self) -> int:
        return self.config.joints[0].table.spec(Register.GOAL_POSITION).address

    # --- the cycle's read ----------------------------------------------------------------
    def _subset_reader(self, ids: tuple[int, ...]) -> GroupStateRead:
        if ids not in self._subset_readers:
            self._subset_readers[ids] = self.bus.group_reader(
                self.layout.address, self.layout.size, list(ids), self.fast_sync_read)
        return self._subset_readers[ids]

    def _poll(self, deadline: float, probe: bool = True) -> ReadOutcome:
        """One cycle's state read, retried for the missing servos while time allows."""
        values: dict[int, dict[str, int]] = {}
        reader = self._reader
        started = self._clock()
        unresponsive: list[int] = []
        probed: set[int] = set()
        read_at: dict[int, float] = {}
        for attempt in range(self.config.safety.read_retries + 1):
            t0 = self._clock()
            result = self.bus.group_read(reader)
            log.debug("attempt %d at %.4f: result %d, %d of %d in %.1f ms", attempt, t0, result,
                      len(reader.received), len(reader.ids), 1e3 * (self._clock() - t0))
            for i, data in reader.received.items():
                v = self.layout.decode(data)
                if not self._is_stale(i, v["tick"], t0):
                    values[i] = v
                    read_at[i] = t0
            pending = [i for i in self.ids if i not in values]
            if not pending:
                break
            # A servo that stops answering cuts the chain there; a lost reply loses it all.
            cut = len(pending) < len(reader.ids) or attempt > 0
            if probe and cut and pending[0] not in probed:
                probed.add(pending[0])
                unresponsive += self._probe(pending[0])
            reader = self._subset_reader(tuple(pending))
            if self._clock() + 1e-3 * reader.timeout_ms > deadline:
                break
        if probe and pending and not probed:  # every reply lost: is the first servo there?
            unresponsive += self._probe(pending[0])
        for i, v in values.items():
            self._unresponsive.discard(i)
            self._sampled[i] = (read_at[i], v["tick"])
        ok = len(values) == len(self.ids)
        if not ok:
            log.debug("state read at %.4f failed: no valid data from %s", started,
                      [i for i in self.ids if i not in values])
        self._store(values, started, ok)
        t = self._clock()
        return ReadOutcome(
            time=t,
            ok=ok,
            hardware_error={i: v["hardware_error"] for i, v in values.items()},
            temperature={i: float(v["temperature"]) for i, v in values.items()},
            voltage={i: v["voltage"] * 0.1 for i, v in values.items()},
            unresponsive=tuple(unresponsive),
        )

    def _is_stale(self, dxl_id: int, tick: int, t_read: float) -> bool:
        """True when a reply's Realtime Tick lags the host clock by half a period or more.

        A late reply to an earlier read (it arrived after that read gave up) must not
        pass for fresh data.
        """
        last = self._sampled.get(dxl_id)
        if last is None:
            return False
        t_last, tick_last = last
        advance_ms = (tick - tick_last) % 32768
        return advance_ms < (t_read - t_last) * 1000.0 - 500.0 * self._dt

    def _probe(self, dxl_id: int) -> list[int]:
        """Ping the first servo that did not answer; report it when it stays silent."""
        if self.bus.probe(dxl_id):
            return []
        if dxl_id not in self._unresponsive:
            self._unresponsive.add(dxl_id)
            k = self.ids.index(dxl_id)
            info = self._info[k]
            self._event("unresponsive", (dxl_id,),
                        f"servo {dxl_id} ({info.joint}, {info.model}) does not answer")
            log.error("servo %d (%s) does not answer", dxl_id, info.joint)
        return [dxl_id]

    def _store(self, values: dict[int, dict[str, int]], stamp: float, ok: bool) -> None:
        n = len(self.ids)
        tel = self.telemetry
        arrays = {name: (getattr(tel, name).copy() if tel is not None else np.zeros(n))
                  for name in ("current", "temperature", "voltage", "tick", "hardware_error")}
        for k, i in enumerate(self.ids):
            v = values.get(i)
            if v is None:
                continue
            arrays["current"][k] = v["current"]
            arrays["temperature"][k] = v["temperature"]
            arrays["voltage"][k] = v["voltage"] * 0.1
            arrays["tick"][k] = v["tick"]
            arrays["hardware_error"][k] = v["hardware_error"]
        self.telemetry = Telemetry(**arrays)
        if not ok:
            return
        pos = np.array([values[i]["position"] for i in self.ids], dtype=np.int64)
        vel = np.array([values[i]["velocity"] for i in self.ids], dtype=np.int64)
        self._raw_position = pos
        self._state = JointState(self.tick_map.to_rad(pos), self.tick_map.velocity_to_rad_s(vel),
                                 stamp)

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
            else:
                present = {i: int(t) for i, t in zip(self.ids, self._raw_position)}
                if outcome.ok or self._last_written is None:
                    self.bus.sync_write(self._goal_address(), 4, present)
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

    def send_positions(self, q_target: np.ndarray) -> CommandReport:
        """Command joint positions through the safety filter; refused when stopped.

        A failed or stale state read holds the last goal instead (``held`` in the report).

        Raises:
            SafetyError: Malformed target (nothing is sent).
            ServoFaultError: The rig is stopped; recover with :meth:`reboot` or a reconnect.
        """
        self._require_connected()
        q_target = np.array(q_target, dtype=float)
        if q_target.shape != (self.rig.nq,):
            raise SafetyError(f"target must have shape ({self.rig.nq},), got {q_target.shape}")
        if not np.all(np.isfinite(q_target)):
            raise SafetyError(f"target is not finite: {q_target.tolist()}")
        if self.safety.stopped is not None:
            raise ServoFaultError(self.safety.stopped)
        g = self.config.file.gripper
        if g is not None and self._gripper_target is not None:
            k = self.rig.joint_index(g.joint)
            q_target[k] = self._gripper_step(k)
        if not self.safety.may_write(self._clock()):
            reason = self.safety.blocked_reason(self._clock())
            q_hold = self.filter.hold()
            return CommandReport(q_hold, q_target, np.abs(q_hold - q_target) > 1e-12, True,
                                 (f"write blocked: {reason}",))
        return super().send_positions(q_target)

    def _gripper_step(self, k: int) -> float:
        """Next gripper target [rad]: toward open/closed, slowing so it stops on it."""
        last = float(self.filter.q_cmd[k])
        err = self._gripper_target - last
        v = min(self.limits.v_max[k], float(braking_speed(
            np.array([abs(err)]), self.limits.a_max[k:k + 1], self._dt)[0]))
        return last + float(np.clip(err, -v * self._dt, v * self._dt))

    def _write_goal(self, q: np.ndarray) -> None:
        ticks = self.tick_map.to_ticks(q)
        self.bus.sync_write(self._goal_address(), 4, dict(zip(self.ids, ticks.tolist())))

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
                self.filter.reset(self._state.q)
        finally:
            if not self.connected and not was_open:
                self.bus.close()
