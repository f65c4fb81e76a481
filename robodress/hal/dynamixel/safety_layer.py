"""The hardware rules on top of :mod:`robodress.safety` (pure: no bus, the clock is passed in).

The joint-limit and speed rules stay in :mod:`robodress.safety` (the backend's
command filter); this layer decides, from each cycle's state read, whether the
next goal may be written and when the rig must stop:

- a failed or stale read blocks the next write;
- ``max_failed_cycles`` consecutive failed cycles give a safe stop;
- a hardware error on any servo gives an immediate stop, with a report naming
  the servo, its model and the decoded Hardware Error Status bits;
- a temperature or input voltage outside the configured bounds warns first,
  then stops.

A stop latches until :meth:`SafetyLayer.clear` (the backend calls it only after an
explicit reboot or a new connection).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from robodress.errors import HardwareError
from robodress.hal.dynamixel.registers import decode_hardware_error

log = logging.getLogger(__name__)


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
        kind: ``hardware_error``, ``unresponsive``, ``temperature`` or ``voltage``.
        bits: Hardware Error Status value (0 for other kinds).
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
            return f"{who}: {', '.join(self.errors)} (Hardware Error Status 0x{self.bits:02x})"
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


@dataclass(frozen=True)
class ReadOutcome:
    """One cycle's state read as the safety layer sees it.

    Attributes:
        time: When the read finished [s].
        ok: Every servo answered with valid data.
        hardware_error: id -> Hardware Error Status (nonzero entries matter).
        temperature: id -> Present Temperature [C].
        voltage: id -> Present Input Voltage [V].
        unresponsive: Ids confirmed silent (a probe got no answer).
    """

    time: float
    ok: bool
    hardware_error: dict[int, int] = field(default_factory=dict)
    temperature: dict[int, float] = field(default_factory=dict)
    voltage: dict[int, float] = field(default_factory=dict)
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


class SafetyLayer:
    """Decides per cycle whether goals may be written and when to stop.

    Args:
        servos: The servos on the bus.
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
        if self.stopped is not None:
            return f"stopped: {self.stopped}"
        if not self.last_read_ok:
            return "the last state read failed"
        return "the last state read is stale"

    def on_read(self, r: ReadOutcome) -> Verdict:
        """Judge one cycle's read; a returned stop latches until :meth:`clear`."""
        warnings: list[str] = []
        hw = [
            ServoFault(self.servos[i], "hardware_error", bits, decode_hardware_error(bits))
            for i, bits in sorted(r.hardware_error.items())
            if bits and i in self.servos
        ]
        if hw:
            return self._stop("hardware error", hw, r.time, warnings)
        bounds = self._bounds(r, warnings)
        if bounds:
            return self._stop("temperature or voltage out of bounds", bounds, r.time, warnings)
        if r.ok:
            self.failed_cycles = 0
            self.last_read_ok = True
            self.last_ok_read = r.time
            return Verdict(self.stopped, tuple(warnings))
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

    def _bounds(self, r: ReadOutcome, warnings: list[str]) -> list[ServoFault]:
        lim = self.limits
        faults = []
        for i, temp in sorted(r.temperature.items()):
            if i not in self.servos:
                continue
            if temp >= lim.temperature_stop_c:
                faults.append(ServoFault(self.servos[i], "temperature", value=temp))
            elif temp >= lim.temperature_warn_c:
                self._warn(i, "temperature", f"{temp:g} C (stop at {lim.temperature_stop_c:g})",
                           warnings)
        for i, volt in sorted(r.voltage.items()):
            if i not in self.servos:
                continue
            if not lim.voltage_min_v <= volt <= lim.voltage_max_v:
                faults.append(ServoFault(self.servos[i], "voltage", value=volt))
            elif (volt < lim.voltage_min_v + lim.voltage_warn_margin_v
                  or volt > lim.voltage_max_v - lim.voltage_warn_margin_v):
                self._warn(i, "voltage", f"{volt:g} V (bounds {lim.voltage_min_v:g}-"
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
