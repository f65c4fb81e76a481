"""An emulated Dynamixel Protocol 2.0 bus for tests and benchmarks (no hardware needed).

:class:`Emulator` runs a chain of :class:`ServoSpec` servos behind a pty that
the unmodified dynamixel-sdk opens as its serial port.
"""

from robodress.hal.dynamixel.emulator.chain import FaultConfig, ServoChain
from robodress.hal.dynamixel.emulator.handle import Emulator
from robodress.hal.dynamixel.emulator.server import EmulatorOptions
from robodress.hal.dynamixel.emulator.servo import FAULT_BITS, EmulatedServo, ServoSpec

__all__ = [
    "FAULT_BITS",
    "EmulatedServo",
    "Emulator",
    "EmulatorOptions",
    "FaultConfig",
    "ServoChain",
    "ServoSpec",
]
