"""Checks on a real rig: run with ROBODRESS_PORT=/dev/serial/by-id/... pytest -m hardware.

ROBODRESS_HW_CONFIG names the hardware config (the reference rig's by default); its
port is replaced by ROBODRESS_PORT. Nothing here moves a joint: the backend holds
the measured pose.
"""

import os
import time

import numpy as np
import pytest

from robodress.hal.dynamixel.backend import DynamixelBackend
from robodress.hal.dynamixel.bus import DynamixelBus
from robodress.hal.dynamixel.config import load_hw_config
from robodress.hal.dynamixel.emulator.rig import REFERENCE_CONFIG

PORT = os.environ.get("ROBODRESS_PORT")
pytestmark = [
    pytest.mark.hardware,
    pytest.mark.skipif(not PORT, reason="set ROBODRESS_PORT to a real Dynamixel port"),
]


@pytest.fixture(scope="module")
def hw(rig):
    return load_hw_config(os.environ.get("ROBODRESS_HW_CONFIG", REFERENCE_CONFIG), rig)


def test_every_configured_servo_answers_with_its_model(hw):
    with DynamixelBus(PORT, hw.file.baud, hw.file.latency_ms) as bus:
        for j in hw.joints:
            info = bus.read_model(j.dxl_id)
            assert info.model_number == j.table.number, j.joint


def test_backend_holds_the_pose_for_a_second(rig, hw):
    bus = DynamixelBus(PORT, hw.file.baud, hw.file.latency_ms)
    with DynamixelBackend(rig, hw, bus=bus) as be:
        q0 = be.read_state().q
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            report = be.send_positions(q0)
            be.wait_for_tick()
            assert not report.held
        assert np.allclose(be.read_state().q, q0, atol=0.02)
        assert be.stop_report is None
