"""Our layer over dynamixel-sdk handles the SDK's known 4.1.0 behaviour."""

import time

import numpy as np
import pytest
from dynamixel_sdk import (
    COMM_PORT_BUSY,
    COMM_SUCCESS,
    GroupSyncRead,
    PacketHandler,
    Protocol2PacketHandler,
)

from robodress.errors import HardwareError
from robodress.hal.dynamixel.bus import BusError, DxlPort, DynamixelBus, PortLostError
from robodress.hal.dynamixel.crc import crc16, crc16_fixed
from robodress.hal.dynamixel.emulator import Emulator, ServoSpec
from robodress.hal.dynamixel.registers import Register, control_table

XM430 = control_table("XM430-W350")


@pytest.fixture
def bus(chain3):
    with DynamixelBus(chain3.port, latency_ms=0.5, slack_ms=10.0) as b:
        yield b


def test_group_read_keeps_the_alert_bit_the_sdk_drops(bus, sdk, chain3):
    chain3.hardware_error(2, "overload")
    port, ph = sdk
    gsr = GroupSyncRead(port, ph, 132, 4)
    for i in (1, 2, 3):
        gsr.addParam(i)
    assert gsr.txRxPacket() == COMM_SUCCESS  # the SDK says nothing about the alert
    reader = bus.group_reader(132, 4, [1, 2, 3], fast=False)
    assert bus.group_read(reader) == COMM_SUCCESS
    assert reader.errors == {1: 0, 2: 0x80, 3: 0}
    fast = bus.group_reader(132, 4, [1, 2, 3], fast=True)
    bus.group_read(fast)
    assert fast.errors[2] == 0x80 and not fast.missing


def test_missing_servo_is_named_not_read_as_zero(bus, sdk, chain3):
    port, ph = sdk
    chain3.silence(2)
    gsr = GroupSyncRead(port, ph, 132, 4)
    for i in (1, 2, 3):
        gsr.addParam(i)
    assert gsr.txRxPacket() != COMM_SUCCESS
    assert gsr.getData(1, 132, 4) == 0  # the SDK's 0 for a failed read
    for fast in (False, True):
        reader = bus.group_reader(132, 4, [1, 2, 3], fast=fast)
        assert bus.group_read(reader) != COMM_SUCCESS
        assert reader.missing == [2, 3] and reader.received[1] == bytes((0, 8, 0, 0))


def test_dropped_replies_lose_only_that_servo(bus, chain3):
    chain3.set_faults(drop_rate=0.3)
    reader = bus.group_reader(132, 4, [1, 2, 3], fast=False)
    partial = 0
    for _ in range(40):
        bus.group_read(reader)
        assert set(reader.received) | set(reader.missing) == {1, 2, 3}
        partial += 0 < len(reader.missing) < 3
    assert partial > 0


def test_negative_values_are_signed(bus, chain3):
    bus.write(1, XM430, Register.OPERATING_MODE, 4)  # extended position: negative goals
    bus.write(1, XM430, Register.GOAL_POSITION, -5)
    assert bus.read(1, XM430, Register.GOAL_POSITION) == -5
    bus.write(1, XM430, Register.HOMING_OFFSET, -300)
    assert bus.read(1, XM430, Register.HOMING_OFFSET) == -300


def test_timeout_comes_from_the_real_latency(bus, sdk, chain3):
    port, ph = sdk
    chain3.silence(3)
    t0 = time.monotonic()
    ph.read4ByteTxRx(port, 3, 132)
    sdk_wait = time.monotonic() - t0
    bus.port.slack_ms = 3.0
    t0 = time.monotonic()
    assert not bus.probe(3)
    ours = time.monotonic() - t0
    assert sdk_wait > 0.030  # 2 x 16 ms latency constant
    assert ours < min(0.015, 0.5 * sdk_wait)  # 2 x 0.5 ms + 3 ms slack here


def test_tx_stuffing_is_sent(bus, chain3):
    bus.write(2, XM430, Register.PROFILE_VELOCITY, 0xFDFDFFFF)  # FF FF FD FD
    assert chain3.get(2, "Profile Velocity") == 0xFDFDFFFF
    assert bus.read(2, XM430, Register.PROFILE_VELOCITY) == 0xFDFDFFFF


def test_busy_flag_left_by_an_exception_is_cleared(chain3):
    class Interrupted(DxlPort):
        armed = True

        def readPort(self, length):  # noqa: N802
            if self.armed:
                self.armed = False
                raise KeyboardInterrupt
            return super().readPort(length)

    bus = DynamixelBus(chain3.port, latency_ms=0.5, slack_ms=10.0)
    bus.port = Interrupted(chain3.port, 0.5, 10.0)
    bus.open()
    with pytest.raises(KeyboardInterrupt):
        bus.read(1, XM430, Register.PRESENT_POSITION)
    ph = PacketHandler(2.0)
    bus.port.is_using = True  # what the SDK alone leaves behind
    assert ph.ping(bus.port, 1)[1] == COMM_PORT_BUSY
    assert bus.read(1, XM430, Register.PRESENT_POSITION) == 2048
    bus.close()


def test_broadcast_ping_waits_only_for_the_ids_asked(bus):
    t0 = time.monotonic()
    found = bus.broadcast_ping(max_id=10)
    assert time.monotonic() - t0 < 0.1
    assert {i: f.model for i, f in found.items()} == {
        1: "XM540-W270", 2: "XM430-W350", 3: "XL430-W250"}


def test_scan_across_bauds_and_setup_helpers():
    specs = [ServoSpec(1, "XM430-W350", baud_code=1), ServoSpec(2, "XM430-W350", baud_code=3)]
    with Emulator(specs, mode="thread") as emu, DynamixelBus(emu.port, slack_ms=10.0) as bus:
        found = bus.scan([57600, 1_000_000, 4_500_000], max_id=5)
        assert sorted((f.dxl_id, f.baud) for f in found) == [(1, 57600), (2, 1_000_000)]
        assert bus.baud == 1_000_000
        info = bus.read_model(2)
        assert (info.model, info.firmware) == ("XM430-W350", 48)
        with pytest.raises(HardwareError, match="already taken"):
            bus.set_id(2, 2, XM430)
        bus.set_id(2, 9, XM430)
        assert bus.ping(2) is None and bus.ping(9).model_number == 1020
        bus.set_servo_baud(9, 4_500_000, XM430)
        bus.set_line_speed(4_500_000)  # the SDK alone refuses this speed
        assert bus.ping(9) is not None
        bus.write(9, XM430, Register.TORQUE_ENABLE, 1)
        assert bus.read_positions([9], {9: XM430}) == {9: 2048}
        assert emu.get(9, "Torque Enable") == 0


def test_servo_errors_raise_with_the_decoded_error(bus):
    bus.write(1, XM430, Register.TORQUE_ENABLE, 1)
    with pytest.raises(BusError, match="access error"):
        bus.write(1, XM430, Register.OPERATING_MODE, 3)
    with pytest.raises(BusError, match="no status packet"):
        bus.read(7, XM430, Register.PRESENT_POSITION)


def test_a_vanished_port_raises(chain3, bus):
    chain3.vanish()
    time.sleep(0.05)
    with pytest.raises(PortLostError):
        for _ in range(3):
            bus.read(1, XM430, Register.PRESENT_POSITION)


def test_opening_a_missing_port_raises():
    with pytest.raises(PortLostError, match="cannot open"):
        DynamixelBus("/dev/does-not-exist").open()


def test_our_crcs_match_the_sdks():
    sdk = Protocol2PacketHandler()
    rng = np.random.default_rng(0)
    for length in (1, 2, 7, 64, 65, 281):
        for _ in range(5):
            data = rng.integers(0, 256, length).tolist()
            want = sdk.updateCRC(0, data, length)
            assert crc16(bytes(data)) == want and crc16_fixed(bytes(data)) == want
            start = int(rng.integers(0, 65536))
            assert crc16(bytes(data), start) == sdk.updateCRC(start, data, length)
