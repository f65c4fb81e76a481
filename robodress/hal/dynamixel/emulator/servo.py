"""One emulated X-series servo: its control table in memory, its motion and its faults.

The servo is driven by wall-clock time passed in (``now`` [s]); state is
advanced lazily to ``now`` whenever the servo is touched, so an idle emulator
costs nothing. Behaviour follows the ROBOTIS e-manual for the X series: EEPROM
items (below Torque Enable) are locked while torque is on (Access Error 7),
Hardware Error Status sets the Alert bit in every status packet and the errors
named in Shutdown switch torque off, the Bus Watchdog stops the servo when the
host falls silent (with torque on, longer than its value x 20 ms since the last
instruction to this servo): it then reads -1 and every goal write (PWM, current,
velocity, position) fails with a Data Range Error until the host writes it 0;
reboot restores the RAM area, and motion runs toward the goal at Profile
Velocity (and Profile Acceleration when set).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from robodress.hal.dynamixel.registers import (
    ALERT_BIT,
    BAUD_RATES,
    EXTENDED_POSITION_RANGE,
    OPERATING_MODES,
    PROFILE_ACCELERATION_UNIT,
    READ_ONLY,
    WATCHDOG_UNIT_S,
    ControlTable,
    Register,
    control_table,
)
from robodress.hal.dynamixel.units import pack, unpack

ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7

#: Velocity Limit defaults [0.229 rpm] of the models the reference rig uses.
_VELOCITY_LIMIT_DEFAULT = {"XM430-W350": 200, "XM540-W270": 128, "XL430-W250": 265}
_POSITION_MODES = (
    OPERATING_MODES["position"],
    OPERATING_MODES["extended_position"],
    OPERATING_MODES["current_based_position"],
)

#: Goal values a tripped Bus Watchdog refuses (Data Range Error) until it is written 0.
_GOALS = ("Goal PWM", "Goal Current", "Goal Velocity", "Goal Position")

FAULT_BITS = {
    "input_voltage": 1 << 0,
    "overheating": 1 << 2,
    "encoder": 1 << 3,
    "electrical_shock": 1 << 4,
    "overload": 1 << 5,
}


@dataclass
class ServoSpec:
    """How to build an emulated servo.

    Attributes:
        dxl_id: Bus id (0-252).
        model: Model name, e.g. ``XM430-W350``.
        position: Start position [ticks, raw, before Homing Offset].
        baud_code: Baud Rate register value (3 = 1 Mbps).
        firmware: Firmware Version (>= 45 answers Fast Sync Read).
        homing_offset: Homing Offset register value stored in EEPROM [ticks].
    """

    dxl_id: int
    model: str
    position: int = 2048
    baud_code: int = 3
    firmware: int = 48
    homing_offset: int = 0


@dataclass
class GoalWrite:
    """A Goal Position write that reached the servo: time [s] and value [ticks]."""

    t: float
    ticks: int


@dataclass
class EmulatedServo:
    """An X-series servo in memory (see the module docstring)."""

    spec: ServoSpec
    now: float
    table: ControlTable = field(init=False)
    mem: bytearray = field(init=False)
    silent: bool = False
    boot_until: float = 0.0
    goal_log: list[GoalWrite] = field(default_factory=list)
    log_goals: bool = True
    #: Every Torque Enable write that reached the servo: (time [s], value).
    torque_log: list[tuple[float, int]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.table = control_table(self.spec.model)
        self.mem = bytearray(1024)
        # Register and str keys hash alike (StrEnum), so one dict serves both.
        self._spec = {n: (sp.address, sp.size, sp.signed) for n, sp in self.table.items.items()}
        self._indirect_ranges = [(d0, d0 + c, a0) for a0, d0, c in self.table.indirect_banks]
        self._indirect_area = [(a0, a0 + 2 * c) for a0, _, c in self.table.indirect_banks]
        self._imap: dict[tuple[int, int], list[int]] = {}
        self._addr = {name: s.address for name, s in self.table.items.items()}
        self._owner: list[str | None] = [None] * 1024
        for name, s in sorted(self.table.items.items(), key=lambda kv: -kv[1].address):
            for a in range(s.address, s.address + s.size):
                self._owner[a] = self._owner[a] or name
        self._pos = float(self.spec.position)  # actual position [ticks, raw]
        self._vel = 0.0  # [ticks/s]
        self._last_comm = self.now
        self._boot_time = self.now
        self._set(Register.MODEL_NUMBER, self.table.number)
        self._set(Register.FIRMWARE_VERSION, self.spec.firmware)
        self._set(Register.ID, self.spec.dxl_id)
        self._set(Register.BAUD_RATE, self.spec.baud_code)
        self._set(Register.RETURN_DELAY_TIME, 250)
        self._set(Register.OPERATING_MODE, OPERATING_MODES["position"])
        self._set(Register.TEMPERATURE_LIMIT, 80)
        self._set(Register.MAX_VOLTAGE_LIMIT, 160)
        self._set(Register.MIN_VOLTAGE_LIMIT, 95)
        self._set(Register.VELOCITY_LIMIT, _VELOCITY_LIMIT_DEFAULT.get(self.table.model, 200))
        self._set(Register.MAX_POSITION_LIMIT, self.table.max_ticks)
        self._set(Register.MIN_POSITION_LIMIT, self.table.min_ticks)
        self._set(Register.SHUTDOWN, FAULT_BITS["overheating"] | FAULT_BITS["electrical_shock"]
                  | FAULT_BITS["overload"])
        self._set(Register.HOMING_OFFSET, self.spec.homing_offset)
        self._set(Register.PRESENT_INPUT_VOLTAGE, 120)
        self._set(Register.PRESENT_TEMPERATURE, 32)
        self._reset_ram()

    # --- memory ----------------------------------------------------------------------------
    def _set(self, register: Register | str, value: int) -> None:
        a, n, _ = self._spec[register]
        self.mem[a : a + n] = (int(value) & ((1 << (8 * n)) - 1)).to_bytes(n, "little")

    def get(self, register: Register | str) -> int:
        """A register's value (signed where the item is signed)."""
        a, n, signed = self._spec[register]
        return int.from_bytes(self.mem[a : a + n], "little", signed=signed)

    def _reset_ram(self) -> None:
        """Power-on RAM values: torque off, no errors, goal = present, indirect defaults."""
        eeprom_end = self.table.eeprom_end
        keep = {Register.PRESENT_INPUT_VOLTAGE.value, Register.PRESENT_TEMPERATURE.value}
        saved = {k: self.get(k) for k in keep}
        self.mem[eeprom_end:] = bytes(len(self.mem) - eeprom_end)
        for k, v in saved.items():
            self._set(k, v)
        self._set(Register.STATUS_RETURN_LEVEL, 2)
        for adr0, data0, count in self.table.indirect_banks:
            for i in range(count):
                self.mem[adr0 + 2 * i : adr0 + 2 * i + 2] = bytes(pack(data0 + i, 2))
        self._vel = 0.0
        self._imap = {}
        self._set(Register.GOAL_POSITION, self._present_ticks())
        self._refresh_present()

    @property
    def dxl_id(self) -> int:
        return self.mem[self._addr["ID"]]

    @property
    def baud(self) -> int:
        return BAUD_RATES.get(self.mem[self._addr["Baud Rate"]], 0)

    @property
    def return_delay_s(self) -> float:
        return self.mem[self._addr["Return Delay Time"]] * 2e-6

    @property
    def status_return_level(self) -> int:
        return self.mem[self._addr["Status Return Level"]]

    @property
    def torque_on(self) -> bool:
        return bool(self.mem[self._addr["Torque Enable"]])

    @property
    def error_byte(self) -> int:
        """Alert bit when a hardware error is pending."""
        return ALERT_BIT if self.get(Register.HARDWARE_ERROR_STATUS) else 0

    def answers(self, now: float) -> bool:
        """False while silenced or booting."""
        return not self.silent and now >= self.boot_until

    # --- motion ------------------------------------------------------------------------------
    def _present_ticks(self) -> int:
        return int(round(self._pos)) + self.get(Register.HOMING_OFFSET)

    def _refresh_present(self) -> None:
        self._set(Register.PRESENT_POSITION, self._present_ticks())
        vel_units = int(round(self._vel * (2 * math.pi / self.table.ticks_per_rev)
                              / self.table.velocity_unit))
        self._set(Register.PRESENT_VELOCITY, vel_units)
        current = Register.PRESENT_CURRENT if self.table.has("Present Current") else "Present Load"
        self._set(current, 5 + int(abs(vel_units) // 4))
        self._set(Register.REALTIME_TICK, int((self.now - self._boot_time) * 1000) % 32768)
        goal = self.get(Register.GOAL_POSITION) - self.get(Register.HOMING_OFFSET)
        self._set(Register.MOVING, int(abs(goal - self._pos) > 0.5 or self._vel != 0.0))

    def _refresh_tick(self) -> None:
        self._set(Register.REALTIME_TICK, int((self.now - self._boot_time) * 1000) % 32768)

    def update(self, now: float) -> None:
        """Advance motion and the Bus Watchdog to ``now`` [s]."""
        if now <= self.now:
            return
        wd = self.get(Register.BUS_WATCHDOG)
        if wd > 0 and self.torque_on and now - self._last_comm > wd * WATCHDOG_UNIT_S:
            trip = self._last_comm + wd * WATCHDOG_UNIT_S
            self._advance(trip)
            self._set(Register.BUS_WATCHDOG, -1)
            self._vel = 0.0
            self._set(Register.GOAL_POSITION, self._present_ticks())
        self._advance(now)

    def _advance(self, now: float) -> None:
        dt_total = now - self.now
        if dt_total <= 0:
            return
        self.now = now
        if not self.torque_on or self.get(Register.OPERATING_MODE) not in _POSITION_MODES:
            if self._vel:
                self._vel = 0.0
                self._refresh_present()
            else:
                self._refresh_tick()
            return
        target = float(self.get(Register.GOAL_POSITION) - self.get(Register.HOMING_OFFSET))
        if self._vel == 0.0 and self._pos == target:
            self._refresh_tick()
            return
        ticks_per_rad = self.table.ticks_per_rev / (2 * math.pi)
        prof_v = self.get(Register.PROFILE_VELOCITY) or self.get(Register.VELOCITY_LIMIT)
        v_max = prof_v * self.table.velocity_unit * ticks_per_rad
        a_units = self.get(Register.PROFILE_ACCELERATION)
        a_max = a_units * PROFILE_ACCELERATION_UNIT * ticks_per_rad if a_units else math.inf
        steps = 1 if math.isinf(a_max) else max(1, math.ceil(dt_total / 0.002))
        dt = dt_total / steps
        for _ in range(steps):
            err = target - self._pos
            if abs(err) < 1e-9 and self._vel == 0.0:
                break
            v_goal = math.copysign(min(v_max, abs(err) / dt), err)
            if not math.isinf(a_max):
                v_goal = math.copysign(min(abs(v_goal), math.sqrt(2 * a_max * abs(err))), err)
                dv = max(-a_max * dt, min(a_max * dt, v_goal - self._vel))
                v_goal = self._vel + dv
            step = v_goal * dt
            if abs(step) >= abs(err) and step * err >= 0:
                self._pos, self._vel = target, 0.0
            else:
                self._pos += step
                self._vel = v_goal
        if self._pos == target:
            self._vel = 0.0
        self._refresh_present()

    def unobserved(self, seconds: float) -> None:
        """Do not count ``seconds`` in which the emulator could not listen as host silence.

        A real servo hears the wire all the time; the emulator hears it only while its
        process runs. When it was kept from running and the host's packets waited in the
        pty meanwhile, that time is credited to the Bus Watchdog, so that the watchdog
        trips on a silent host and not on a busy emulator (see the server's
        ``unobserved_time``).
        """
        self._last_comm += max(0.0, float(seconds))

    # --- host access ----------------------------------------------------------------------
    def touch(self, now: float) -> None:
        """Note an instruction for this servo (the Bus Watchdog's heartbeat)."""
        self.update(now)
        self._last_comm = now

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        """(error, data) for a Read of ``length`` bytes at ``address``."""
        if address + length > len(self.mem):
            return ERR_DATA_RANGE, b""
        end = address + length
        if not any(lo < end and address < hi for lo, hi, _ in self._indirect_ranges):
            return 0, bytes(self.mem[address:end])
        targets = self._imap.get((address, length))
        if targets is None:
            targets = [self._indirect_target(a) for a in range(address, end)]
            self._imap[(address, length)] = targets
        return 0, bytes(map(self.mem.__getitem__, targets))

    def _indirect_target(self, address: int) -> int:
        for lo, hi, adr0 in self._indirect_ranges:
            if lo <= address < hi:
                k = adr0 + 2 * (address - lo)
                return (self.mem[k] | self.mem[k + 1] << 8) % len(self.mem)
        return address

    def write(self, address: int, data: bytes) -> int:
        """Apply a Write; returns the status error number (0 = done)."""
        if not data or address + len(data) > len(self.mem):
            return ERR_DATA_LENGTH
        targets = [self._indirect_target(a) for a in range(address, address + len(data))]
        eeprom_end = self.table.eeprom_end
        touched = self._touched_items(targets)
        for name in touched:
            if name in READ_ONLY:
                return ERR_ACCESS
            if self.table.items[name].address < eeprom_end and self.torque_on:
                return ERR_ACCESS
        new = {t: b for t, b in zip(targets, data)}
        err = self._check_values(touched, new)
        if err:
            return err
        for t, b in new.items():
            self.mem[t] = b
        if any(lo <= t < hi for t in new for lo, hi in self._indirect_area):
            self._imap.clear()
        self._after_write(touched)
        return 0

    def _touched_items(self, addresses: list[int]) -> list[str]:
        names: list[str] = []
        for a in addresses:
            name = self._owner[a]
            if name is not None and name not in names:
                names.append(name)
        return names

    def _value_after(self, name: str, new: dict[int, int]) -> int:
        spec = self.table.items[name]
        raw = bytes(new.get(a, self.mem[a]) for a in range(spec.address, spec.address + spec.size))
        return unpack(raw, spec.signed)

    def _check_values(self, touched: list[str], new: dict[int, int]) -> int:
        for name in touched:
            v = self._value_after(name, new)
            if name == "ID" and v > 252:
                return ERR_DATA_RANGE
            if name == "Baud Rate" and v not in BAUD_RATES:
                return ERR_DATA_RANGE
            if name == "Operating Mode" and v not in OPERATING_MODES.values():
                return ERR_DATA_RANGE
            if name == "Torque Enable" and v and self.get(Register.HARDWARE_ERROR_STATUS):
                return ERR_RESULT_FAIL
            if name in _GOALS and self.get(Register.BUS_WATCHDOG) < 0:
                return ERR_DATA_RANGE  # a tripped watchdog refuses goals until it is cleared
            if name == "Goal Position":
                if self.get(Register.OPERATING_MODE) == OPERATING_MODES["position"]:
                    lo = self.get(Register.MIN_POSITION_LIMIT)
                    hi = self.get(Register.MAX_POSITION_LIMIT)
                else:
                    lo, hi = -EXTENDED_POSITION_RANGE, EXTENDED_POSITION_RANGE
                if not lo <= v <= hi:
                    return ERR_DATA_LIMIT
            if name == "Bus Watchdog" and v < 0:
                return ERR_DATA_RANGE
        return 0

    def _after_write(self, touched: list[str]) -> None:
        if "Goal Position" in touched and self.log_goals:
            self.goal_log.append(GoalWrite(self.now, self.get(Register.GOAL_POSITION)))
        if "Torque Enable" in touched:
            self.torque_log.append((self.now, self.get(Register.TORQUE_ENABLE)))
        if "Torque Enable" in touched and not self.torque_on:
            self._vel = 0.0
        if "Torque Enable" in touched and self.torque_on:
            # Switching torque on clears a watchdog trip's motion; the servo holds its goal.
            self._vel = 0.0
        if "Homing Offset" in touched:
            self._refresh_present()

    # --- faults and reboot ---------------------------------------------------------------
    def raise_hardware_error(self, kind: str) -> None:
        """Set a Hardware Error Status bit (``overload``, ``overheating``, ...)."""
        bit = FAULT_BITS[kind]
        self._set(Register.HARDWARE_ERROR_STATUS, self.get(Register.HARDWARE_ERROR_STATUS) | bit)
        if kind == "overheating":
            self._set(Register.PRESENT_TEMPERATURE, self.get(Register.TEMPERATURE_LIMIT) + 1)
        if kind == "input_voltage":
            self._set(Register.PRESENT_INPUT_VOLTAGE, self.get(Register.MAX_VOLTAGE_LIMIT) + 10)
        if bit & self.get(Register.SHUTDOWN):
            self._set(Register.TORQUE_ENABLE, 0)
            self._vel = 0.0

    def reboot(self, now: float, boot_time: float) -> None:
        """Restart: RAM to power-on values, errors cleared; silent for ``boot_time`` [s]."""
        self.update(now)
        self._set(Register.PRESENT_TEMPERATURE, min(self.get(Register.PRESENT_TEMPERATURE), 40))
        self._set(Register.PRESENT_INPUT_VOLTAGE, 120)
        self._reset_ram()
        self._boot_time = now
        self._last_comm = now
        self.boot_until = now + boot_time
