"""Dynamixel X-series servos (Protocol 2.0) behind the HAL, through dynamixel-sdk.

- :mod:`~robodress.hal.dynamixel.registers`: control tables from the SDK's ``.model`` files.
- :mod:`~robodress.hal.dynamixel.units`: ticks <-> rad (pure).
- :mod:`~robodress.hal.dynamixel.config`: hardware configs and calibration files.
- :mod:`~robodress.hal.dynamixel.bus`: the SDK with its 4.1.0 quirks handled; scans and setup.
- :mod:`~robodress.hal.dynamixel.safety_layer`: when to write, when to stop (pure).
- :mod:`~robodress.hal.dynamixel.backend`: :class:`DynamixelBackend`.
- :mod:`~robodress.hal.dynamixel.emulator`: an emulated bus for tests and benchmarks.
"""

from robodress.hal.dynamixel.backend import BusEvent, DynamixelBackend, Telemetry
from robodress.hal.dynamixel.bus import BusError, DynamixelBus, PingInfo, PortLostError
from robodress.hal.dynamixel.config import (
    CalibrationFile,
    HardwareConfig,
    JointCalibration,
    load_hw_config,
    read_calibration,
    write_calibration,
    write_hw_config,
)
from robodress.hal.dynamixel.registers import Register, control_table
from robodress.hal.dynamixel.safety_layer import ServoFaultError, StopReport

__all__ = [
    "BusError",
    "BusEvent",
    "CalibrationFile",
    "DynamixelBackend",
    "DynamixelBus",
    "HardwareConfig",
    "JointCalibration",
    "PingInfo",
    "PortLostError",
    "Register",
    "ServoFaultError",
    "StopReport",
    "Telemetry",
    "control_table",
    "load_hw_config",
    "read_calibration",
    "write_calibration",
    "write_hw_config",
]
