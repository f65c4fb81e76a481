"""Fixtures: the reference rig's hardware config and emulated buses (threads in this process)."""

from __future__ import annotations

import pytest
from dynamixel_sdk import PacketHandler, PortHandler

from robodress.hal.dynamixel.config import load_hw_config
from robodress.hal.dynamixel.emulator import Emulator, ServoSpec
from robodress.hal.dynamixel.emulator.rig import REFERENCE_CONFIG


@pytest.fixture(scope="session")
def ref_config(rig):
    return load_hw_config(REFERENCE_CONFIG, rig)


@pytest.fixture
def chain3():
    """Three servos (ids 1-3) at 1 Mbps on an emulated bus."""
    specs = [
        ServoSpec(1, "XM540-W270", 2048),
        ServoSpec(2, "XM430-W350", 1000),
        ServoSpec(3, "XL430-W250", 3000),
    ]
    with Emulator(specs, mode="thread") as emu:
        yield emu


@pytest.fixture
def sdk(chain3):
    """The unmodified SDK's port and packet handler on ``chain3``."""
    port = PortHandler(chain3.port)
    assert port.openPort() and port.setBaudRate(1_000_000)
    yield port, PacketHandler(2.0)
    port.closePort()
