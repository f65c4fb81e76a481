"""The hardware rules on top of :mod:`robodress.safety` (pure: no bus, the clock is passed in).

The joint-limit and speed rules stay in :mod:`robodress.safety` (the backend's
command filter); this layer decides, from each cycle's state read, whether the
next goal may be written and when the rig must stop:

- a failed or stale read blocks the next write;
- ``max_failed_cycles`` consecutive failed cycles give a safe stop;
- a hardware error on any servo gives an immediate stop, with a report naming
  the servo, its model and the decoded Hardware Error Status bits (also when only
  the Alert bit of a status packet showed it);
- a tripped Bus Watchdog (the register reads -1: the servo stopped itself after
  the host fell silent and now refuses goals) gives an immediate stop, with a
  report naming the servos and how to recover;
- a temperature or input voltage outside the configured bounds warns first,
  then stops.

Each read arrives as arrays in the order of the servos the layer was built with
(q order), so the common case, a clean read, costs a few vectorised checks.

A stop latches until :meth:`SafetyLayer.clear` (the backend calls it only after an
explicit reboot or a new connection).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from robodress.errors import HardwareError
from robodress.hal.dynamixel.registers import decode_hardware_error

log = logging.getLogger(__name__)

#: The reason of a stop for a tripped Bus Watchdog.
WATCHDOG_TRIPPED = (
    "Bus Watchdog tripped (the host was silent longer than the watchdog period): those "
    "servos stopped and refuse goals until it is cleared; recover with "
    "DynamixelBackend.rearm()"
)


@dataclass(frozen=True)
class ServoInfo:
    """Who a servo is, for reports."""

    dxl_id: int
    joint: str
    model: str


@dataclass(frozen=True)
class ServoFault:
    """One servo's fault.

    Attributes:
        servo: The servo.
        kind: ``hardware_error``, ``watchdog``, ``unresponsive``, ``temperature`` or
            ``voltage``.
        bits: Hardware Error Status value (0 for other kinds, and for a hardware error
            seen only through the Alert bit when the status could not be read).
        errors: The decoded error names.
        value: The measurement at fault (temperature [C], voltage [V]) or None.
    """

    servo: ServoInfo
    kind: str
    bits: int = 0
    errors: tuple[str, ...] = ()
    value: float | None = None

    def __str__(self) -> str:
        s = self.servo
        who = f"servo {s.dxl_id} ({s.joint}, {s.model})"
        if self.kind == "hardware_error":
            if not self.bits:
                return (f"{who}: hardware error (Alert bit in its status packet; Hardware "
                        "Error Status not read)")
            return f"{who}: {', '.join(self.errors)} (Hardware Error Status 0x{self.bits:02x})"
        if self.kind == "watchdog":
            return f"{who}: Bus Watchdog tripped (reads -1)"
        if self.kind == "unresponsive":
            return f"{who}: does not answer"
        return f"{who}: {self.kind} {self.value:g} out of bounds"


@dataclass(frozen=True)
class StopReport:
    """Why the rig was stopped."""

    reason: str
    faults: tuple[ServoFault, ...] = ()
    time: float = 0.0

    def __str__(self) -> str:
        text = self.reason
        if self.faults:
            text += ": " + "; ".join(str(f) for f in self.faults)
        return text


class ServoFaultError(HardwareError):
    """The rig was stopped because of a servo or bus fault; :attr:`report` says why."""

    def __init__(self, report: StopReport) -> None:
        self.report = report
        super().__init__(f"safe stop: {report}")


@dataclass(slots=True)
class ReadOutcome:
    """One cycle's state read as the safety layer sees it; arrays in the layer's servo order.

    Attributes:
        time: When the read finished [s].
        ok: Every servo answered with valid data.
        valid: Servos with fresh data this cycle, shape (n,) bool (None: none).
        hardware_error: Hardware Error Status, shape (n,) (read where ``valid``).
        temperature: Present Temperature [C], shape (n,).
        voltage: Present Input Voltage [V], shape (n,).
        bus_watchdog: Bus Watchdog register, shape (n,) (-1: tripped), or None.
        alerts: Id -> Hardware Error Status (None: not read) of servos without fresh data
            whose status packet showed the Alert bit.
        unresponsive: Ids confirmed silent (a probe got no answer).
    """

    time: float
    ok: bool
    valid: np.ndarray | None = None
    hardware_error: np.ndarray | None = None
    temperature: np.ndarray | None = None
    voltage: np.ndarray | None = None
    bus_watchdog: np.ndarray | None = None
    alerts: dict[int, int | None] = field(default_factory=dict)
    unresponsive: tuple[int, ...] = ()


@dataclass(frozen=True)
class Verdict:
    """What the backend must do after a read: stop (with the report) or go on."""

    stop: StopReport | None
    warnings: tuple[str, ...] = ()


@dataclass
class SafetyLimits:
    """Bounds from the hardware config's ``safety`` section."""

    max_failed_cycles: int = 3
    temperature_warn_c: float = 65.0
    temperature_stop_c: float = 72.0
    voltage_min_v: float = 10.0
    voltage_max_v: float = 14.8
    voltage_warn_margin_v: float = 0.5


_GO_ON = Verdict(None)


class SafetyLayer:
    """Decides per cycle whether goals may be written and when to stop.

    Args:
        servos: The servos on the bus, in the order of every :class:`ReadOutcome`'s arrays.
        limits: The bounds.
        control_dt: Control period [s]; a read older than ``stale_factor * control_dt``
            is stale.
        stale_factor: See ``control_dt``.
    """

    def __init__(
        self,
        servos: list[ServoInfo],
        limits: SafetyLimits,
        control_dt: float,
        stale_factor: float = 1.25,
    ) -> None:
        self.order = list(servos)
        self.servos = {s.dxl_id: s for s in servos}
        self.limits = limits
        self.control_dt = control_dt
        self.stale_factor = stale_factor
        self.failed_cycles = 0
        self.last_ok_read: float | None = None
        self.last_read_ok = False
        self.stopped: StopReport | None = None
        self._warned: set[tuple[int, str]] = set()

    def clear(self) -> None:
        """Forget the stop and the failure count (after an explicit reboot or reconnect)."""
        self.failed_cycles = 0
        self.stopped = None
        self.last_read_ok = False
        self.last_ok_read = None
        self._warned.clear()

    def may_write(self, now: float) -> bool:
        """True when the last read succeeded, is fresh, and the rig is not stopped."""
        if self.stopped is not None or not self.last_read_ok or self.last_ok_read is None:
            return False
        return now - self.last_ok_read <= self.stale_factor * self.control_dt

    def blocked_reason(self, now: float) -> str:
        """Why :meth:`may_write` is False at ``now`` [s]."""
        if self.stopped is not None:
            return f"stopped: {self.stopped}"
        if not self.last_read_ok:
            return "the last state read failed"
        return "the last state read is stale"

    def on_read(self, r: ReadOutcome) -> Verdict:
        """Judge one cycle's read; a returned stop latches until :meth:`clear`."""
        warnings: list[str] = []
        hw = self._hardware_faults(r)
        if hw:
            return self._stop("hardware error", hw, r.time, warnings)
        tripped = self._watchdog_faults(r)
        if tripped:
            return self._stop(WATCHDOG_TRIPPED, tripped, r.time, warnings)
        bounds = self._bounds(r, warnings)
        if bounds:
            return self._stop("temperature or voltage out of bounds", bounds, r.time, warnings)
        if r.ok:
            self.failed_cycles = 0
            self.last_read_ok = True
            self.last_ok_read = r.time
            return Verdict(self.stopped, tuple(warnings)) if warnings or self.stopped else _GO_ON
        self.failed_cycles += 1
        self.last_read_ok = False
        silent = [ServoFault(self.servos[i], "unresponsive") for i in r.unresponsive
                  if i in self.servos]
        if self.failed_cycles >= self.limits.max_failed_cycles:
            reason = f"{self.failed_cycles} consecutive failed cycles"
            return self._stop(reason, silent, r.time, warnings)
        return Verdict(self.stopped, tuple(warnings))

    def _stop(self, reason: str, faults: list[ServoFault], t: float,
              warnings: list[str]) -> Verdict:
        if self.stopped is None:
            self.stopped = StopReport(reason, tuple(faults), t)
        self.last_read_ok = False
        return Verdict(self.stopped, tuple(warnings))

    def _flagged(self, r: ReadOutcome, mask: np.ndarray) -> list[int]:
        """Servo positions where ``mask`` holds and the read was valid."""
        return np.flatnonzero(mask & r.valid).tolist() if np.count_nonzero(mask) else []

    def _hardware_faults(self, r: ReadOutcome) -> list[ServoFault]:
        hw = r.hardware_error
        if not r.alerts and (hw is None or not np.count_nonzero(hw)):
            return []  # the usual read: no error anywhere
        faults = []
        seen = set()
        if r.valid is not None and hw is not None:
            for k in self._flagged(r, hw != 0):
                bits = int(hw[k])
                faults.append(ServoFault(self.order[k], "hardware_error", bits,
                                         decode_hardware_error(bits)))
                seen.add(self.order[k].dxl_id)
        for i, bits in sorted(r.alerts.items()):
            if i in self.servos and i not in seen:
                faults.append(ServoFault(self.servos[i], "hardware_error", bits or 0,
                                         decode_hardware_error(bits) if bits else ()))
        return sorted(faults, key=lambda f: f.servo.dxl_id)

    def _watchdog_faults(self, r: ReadOutcome) -> list[ServoFault]:
        if r.valid is None or r.bus_watchdog is None:
            return []
        return [ServoFault(self.order[k], "watchdog")
                for k in self._flagged(r, r.bus_watchdog < 0)]

    def _bounds(self, r: ReadOutcome, warnings: list[str]) -> list[ServoFault]:
        if r.valid is None or r.temperature is None or r.voltage is None:
            return []
        lim = self.limits
        temp, volt, margin = r.temperature, r.voltage, lim.voltage_warn_margin_v
        near = ((temp >= lim.temperature_warn_c) | (volt < lim.voltage_min_v + margin)
                | (volt > lim.voltage_max_v - margin))
        faults = []
        for k in self._flagged(r, near):
            s = self.order[k]
            t = float(temp[k])
            if t >= lim.temperature_stop_c:
                faults.append(ServoFault(s, "temperature", value=t))
            elif t >= lim.temperature_warn_c:
                self._warn(s.dxl_id, "temperature", f"{t:g} C (stop at {lim.temperature_stop_c:g})",
                           warnings)
        for k in self._flagged(r, near):
            s = self.order[k]
            v = float(volt[k])
            if not lim.voltage_min_v <= v <= lim.voltage_max_v:
                faults.append(ServoFault(s, "voltage", value=v))
            elif (v < lim.voltage_min_v + lim.voltage_warn_margin_v
                  or v > lim.voltage_max_v - lim.voltage_warn_margin_v):
                self._warn(s.dxl_id, "voltage", f"{v:g} V (bounds {lim.voltage_min_v:g}-"
                           f"{lim.voltage_max_v:g})", warnings)
        return faults

    def _warn(self, dxl_id: int, what: str, text: str, warnings: list[str]) -> None:
        if (dxl_id, what) in self._warned:
            return
        self._warned.add((dxl_id, what))
        s = self.servos[dxl_id]
        msg = f"servo {dxl_id} ({s.joint}, {s.model}): {what} {text}"
        log.warning(msg)
        warnings.append(msg)
