"""Dynamixel control tables as data, read from the tables dynamixel-sdk ships.

dynamixel-sdk 4.x carries machine-readable control tables in
``dynamixel_easy_sdk/control_table/*.model`` (address, size and name of every
item, the position range and the velocity unit). They are parsed here without
importing the SDK, so the emulator and the config validation share the same
numbers as the real bus. Register names are an :class:`Register` enum; what the
files do not say (read-only items, signed items, error bits, baud codes) is
listed below from the ROBOTIS e-manual for the X series.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from enum import StrEnum
from functools import cache
from pathlib import Path

from robodress.errors import DependencyError, UnknownNameError


class Register(StrEnum):
    """Control table items by their name in the SDK's ``.model`` files."""

    MODEL_NUMBER = "Model Number"
    MODEL_INFORMATION = "Model Information"
    FIRMWARE_VERSION = "Firmware Version"
    ID = "ID"
    BAUD_RATE = "Baud Rate"
    RETURN_DELAY_TIME = "Return Delay Time"
    DRIVE_MODE = "Drive Mode"
    OPERATING_MODE = "Operating Mode"
    HOMING_OFFSET = "Homing Offset"
    TEMPERATURE_LIMIT = "Temperature Limit"
    MAX_VOLTAGE_LIMIT = "Max Voltage Limit"
    MIN_VOLTAGE_LIMIT = "Min Voltage Limit"
    VELOCITY_LIMIT = "Velocity Limit"
    MAX_POSITION_LIMIT = "Max Position Limit"
    MIN_POSITION_LIMIT = "Min Position Limit"
    SHUTDOWN = "Shutdown"
    TORQUE_ENABLE = "Torque Enable"
    LED = "LED"
    STATUS_RETURN_LEVEL = "Status Return Level"
    HARDWARE_ERROR_STATUS = "Hardware Error Status"
    BUS_WATCHDOG = "Bus Watchdog"
    GOAL_CURRENT = "Goal Current"
    GOAL_VELOCITY = "Goal Velocity"
    PROFILE_ACCELERATION = "Profile Acceleration"
    PROFILE_VELOCITY = "Profile Velocity"
    GOAL_POSITION = "Goal Position"
    REALTIME_TICK = "Realtime Tick"
    MOVING = "Moving"
    MOVING_STATUS = "Moving Status"
    PRESENT_PWM = "Present PWM"
    PRESENT_CURRENT = "Present Current"
    PRESENT_LOAD = "Present Load"
    PRESENT_VELOCITY = "Present Velocity"
    PRESENT_POSITION = "Present Position"
    PRESENT_INPUT_VOLTAGE = "Present Input Voltage"
    PRESENT_TEMPERATURE = "Present Temperature"
    INDIRECT_ADDRESS_1 = "Indirect Address 1"
    INDIRECT_DATA_1 = "Indirect Data 1"


#: Items the host can only read (writes give Access Error 7).
READ_ONLY = frozenset(
    {
        "Model Number",
        "Model Information",
        "Firmware Version",
        "Registered Instruction",
        "Hardware Error Status",
        "Realtime Tick",
        "Moving",
        "Moving Status",
        "Present PWM",
        "Present Current",
        "Present Load",
        "Present Velocity",
        "Present Position",
        "Velocity Trajectory",
        "Position Trajectory",
        "Present Input Voltage",
        "Present Temperature",
    }
)

#: Items stored as two's complement.
SIGNED = frozenset(
    {
        "Homing Offset",
        "Bus Watchdog",
        "Goal PWM",
        "Goal Current",
        "Goal Velocity",
        "Goal Position",
        "Present PWM",
        "Present Current",
        "Present Load",
        "Present Velocity",
        "Present Position",
        "Velocity Trajectory",
        "Position Trajectory",
    }
)

#: Baud Rate register value -> bits per second.
BAUD_RATES: dict[int, int] = {
    0: 9600,
    1: 57600,
    2: 115200,
    3: 1_000_000,
    4: 2_000_000,
    5: 3_000_000,
    6: 4_000_000,
    7: 4_500_000,
}

#: Operating Mode register values.
OPERATING_MODES: dict[str, int] = {
    "current": 0,
    "velocity": 1,
    "position": 3,
    "extended_position": 4,
    "current_based_position": 5,
    "pwm": 16,
}

#: Hardware Error Status bit -> meaning.
HARDWARE_ERROR_BITS: dict[int, str] = {
    0: "input voltage error",
    2: "overheating error",
    3: "motor encoder error",
    4: "electrical shock error",
    5: "overload error",
}

#: Protocol 2.0 status error numbers (bits 0-6 of the error byte).
PROTOCOL_ERRORS: dict[int, str] = {
    1: "result fail",
    2: "instruction error",
    3: "CRC error",
    4: "data range error",
    5: "data length error",
    6: "data limit error",
    7: "access error",
}

ALERT_BIT = 0x80
#: Bus Watchdog register unit [s].
WATCHDOG_UNIT_S = 0.020
#: Return Delay Time register unit [s].
RETURN_DELAY_UNIT_S = 2e-6
#: Profile Acceleration unit [rad/s^2] (214.577 rev/min^2).
PROFILE_ACCELERATION_UNIT = 214.577 * 2.0 * 3.141592653589793 / 3600.0
#: First firmware version of the X series that answers Fast Sync Read (ROBOTIS e-manual).
FAST_SYNC_READ_MIN_FIRMWARE = 45
#: Indirect Address / Data pairs per bank on the X series.
INDIRECT_BANK_SIZE = 28
#: Extended position mode range [ticks] (+-256 revolutions).
EXTENDED_POSITION_RANGE = 1_048_575


def decode_hardware_error(bits: int) -> tuple[str, ...]:
    """The named errors set in a Hardware Error Status value."""
    names = [name for bit, name in HARDWARE_ERROR_BITS.items() if bits & (1 << bit)]
    unknown = bits & ~sum(1 << b for b in HARDWARE_ERROR_BITS)
    if unknown:
        names.append(f"unknown bits 0x{unknown:02x}")
    return tuple(names)


def decode_status_error(error: int) -> str:
    """A status packet's error byte in words ("" when it is 0)."""
    parts = []
    number = error & ~ALERT_BIT
    if number:
        parts.append(PROTOCOL_ERRORS.get(number, f"unknown error {number}"))
    if error & ALERT_BIT:
        parts.append("alert (hardware error)")
    return ", ".join(parts)


@dataclass(frozen=True)
class RegisterSpec:
    """Where an item lives: address, size [bytes], whether it is signed."""

    address: int
    size: int
    signed: bool


@dataclass(frozen=True)
class ControlTable:
    """One model's control table and position/velocity units.

    Attributes:
        model: Display name, e.g. ``XM430-W350``.
        number: Model number reported by ping (e.g. 1020).
        items: Item name -> spec.
        zero_ticks: Position value at 0 rad.
        ticks_per_rev: Position resolution [ticks per revolution].
        min_ticks: Smallest position in position mode.
        max_ticks: Largest position in position mode.
        velocity_unit: Present/Goal/Profile Velocity LSB [rad/s].
        indirect_banks: (first address register, first data register, count) per bank.
    """

    model: str
    number: int
    items: dict[str, RegisterSpec]
    zero_ticks: int
    ticks_per_rev: int
    min_ticks: int
    max_ticks: int
    velocity_unit: float
    indirect_banks: tuple[tuple[int, int, int], ...]

    def has(self, register: Register | str) -> bool:
        return _name(register) in self.items

    def spec(self, register: Register | str) -> RegisterSpec:
        """The spec of ``register``.

        Raises:
            UnknownNameError: The model has no such item (the available items are listed).
        """
        name = _name(register)
        try:
            return self.items[name]
        except KeyError:
            raise UnknownNameError(f"{self.model} register", name, self.items) from None

    @property
    def eeprom_end(self) -> int:
        """First address past the EEPROM area (Torque Enable: writes below it need torque off)."""
        return self.spec(Register.TORQUE_ENABLE).address

    def name_at(self, address: int) -> str | None:
        """The item starting at ``address``, or None."""
        for name, spec in self.items.items():
            if spec.address == address:
                return name
        return None


def _name(register: Register | str) -> str:
    return register.value if isinstance(register, Register) else register


def parse_model_file(text: str, model: str, number: int) -> ControlTable:
    """Parse one ``.model`` file's text (pure)."""
    section = ""
    info: dict[str, float] = {}
    units: dict[str, float] = {}
    items: dict[str, RegisterSpec] = {}
    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        parts = line.split("\t")
        if section == "type info" and len(parts) >= 2 and parts[0] != "name":
            info[parts[0]] = float(parts[1])
        elif section == "unit info" and len(parts) >= 2 and parts[0] != "Data Name":
            units[parts[0]] = float(parts[1])
        elif section == "control table" and len(parts) >= 3 and parts[0] != "Address":
            name = parts[2]
            if name not in items:  # the easy SDK's "Indirect ... Read/Write" aliases come later
                items[name] = RegisterSpec(int(parts[0]), int(parts[1]), name in SIGNED)
    lo, hi = int(info["value_of_min_radian_position"]), int(info["value_of_max_radian_position"])
    span = hi - lo
    ticks_per_rev = span + 1 if span % 2 else span
    banks = []
    if "Indirect Address 1" in items and "Indirect Data 1" in items:
        banks.append((items["Indirect Address 1"].address, items["Indirect Data 1"].address,
                      INDIRECT_BANK_SIZE))
    if "Indirect Address Read" in items and items["Indirect Address Read"].address == 578:
        banks.append((578, 634, INDIRECT_BANK_SIZE))
    return ControlTable(
        model=model,
        number=number,
        items=items,
        zero_ticks=int(info["value_of_zero_radian_position"]),
        ticks_per_rev=ticks_per_rev,
        min_ticks=lo,
        max_ticks=hi,
        velocity_unit=units.get("Present Velocity", 1.0),
        indirect_banks=tuple(banks),
    )


@cache
def control_table_dir() -> Path:
    """The SDK's folder of ``.model`` files (found without importing the SDK)."""
    spec = importlib.util.find_spec("dynamixel_easy_sdk")
    if spec is None or not spec.submodule_search_locations:
        raise DependencyError("dynamixel-sdk>=4.1 is needed for its control tables")
    return Path(next(iter(spec.submodule_search_locations))) / "control_table"


def display_name(file_stem: str) -> str:
    """``xm430_w350`` -> ``XM430-W350``."""
    return file_stem.upper().replace("_", "-")


def _key(model: str) -> str:
    return model.strip().upper().replace("_", "-")


@cache
def model_numbers() -> dict[int, str]:
    """Model number -> display name, from the SDK's ``dynamixel.model`` index."""
    out = {}
    for line in (control_table_dir() / "dynamixel.model").read_text().splitlines()[1:]:
        parts = line.strip().split("\t")
        if len(parts) >= 2 and parts[0].isdigit():
            out[int(parts[0])] = display_name(parts[1].removesuffix(".model"))
    return out


def known_models() -> list[str]:
    """Every model with a control table."""
    return sorted(model_numbers().values())


@cache
def control_table(model: str) -> ControlTable:
    """The control table of ``model`` (e.g. ``XM430-W350``; case and ``-``/``_`` do not matter).

    Raises:
        UnknownNameError: No such model (the known models are listed).
    """
    by_name = {name: number for number, name in model_numbers().items()}
    key = _key(model)
    if key not in by_name:
        raise UnknownNameError("Dynamixel model", model, by_name)
    path = control_table_dir() / f"{key.lower().replace('-', '_')}.model"
    return parse_model_file(path.read_text(), key, by_name[key])


def control_table_for_number(number: int) -> ControlTable:
    """The control table of the model that reports ``number`` in a ping."""
    names = model_numbers()
    if number not in names:
        raise UnknownNameError("Dynamixel model number", str(number), map(str, names))
    return control_table(names[number])
