"""The emulated bus speaks Protocol 2.0 to the unmodified dynamixel-sdk."""

import time

import pytest
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

from robodress.hal.dynamixel.emulator import Emulator, ServoSpec
from robodress.hal.dynamixel.emulator import protocol as p
from robodress.hal.dynamixel.units import to_signed


def test_crc_matches_the_sdk():
    data = bytes(range(40))
    assert p.crc16(data) == PacketHandler(2.0).updateCRC(0, list(data), len(data))


def test_stuffing_round_trip_and_status_packets_are_stuffed():
    body = b"\x01\xff\xff\xfd\x02"
    assert p.stuff(body) == b"\x01\xff\xff\xfd\xfd\x02"
    assert p.destuff(p.stuff(body)) == body
    pkt = p.status_packet(1, 0, b"\xff\xff\xfd\x00")
    assert b"\xff\xff\xfd\xfd" in pkt[7:]
    ins = p.InstructionParser().feed(b"\x00garbage" + p.frame(5, b"\x02\x84\x00\x04\x00"))
    assert len(ins) == 1 and ins[0].dxl_id == 5 and ins[0].params == b"\x84\x00\x04\x00"
    assert ins[0].crc_ok


def test_ping_read_write(sdk, chain3):
    port, ph = sdk
    assert ph.ping(port, 2) == (1020, COMM_SUCCESS, 0)
    assert ph.ping(port, 9)[1] == COMM_RX_TIMEOUT
    pos, res, err = ph.read4ByteTxRx(port, 2, 132)
    assert (pos, res, err) == (1000, COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 2, 112, 77) == (COMM_SUCCESS, 0)
    assert chain3.get(2, "Profile Velocity") == 77
    assert ph.read1ByteTxRx(port, 3, 6)[0] == 48  # firmware


def test_eeprom_is_locked_while_torque_is_on(sdk, chain3):
    port, ph = sdk
    assert ph.write1ByteTxRx(port, 1, 11, 4) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 11, 3) == (COMM_SUCCESS, 7)  # Access Error
    assert chain3.get(1, "Operating Mode") == 4
    assert ph.write1ByteTxRx(port, 1, 132, 0)[1] == 7  # read-only item


def test_stuffed_status_packet_is_destuffed_by_the_sdk(sdk, chain3):
    port, ph = sdk
    chain3.force(2, "Homing Offset", -131073)  # little-endian FF FF FD FF
    value, res, _ = ph.read4ByteTxRx(port, 2, 20)
    assert res == COMM_SUCCESS and to_signed(value, 4) == -131073


def test_unstuffed_instruction_is_misparsed_like_firmware(sdk, chain3):
    port, ph = sdk
    # 0xFDFDFFFF = FF FF FD FD on the wire: the SDK does not stuff it, the servo drops an FD.
    ph.write4ByteTxRx(port, 2, 112, 0xFDFDFFFF)
    assert chain3.get(2, "Profile Velocity") != 0xFDFDFFFF


def test_sync_read_fast_sync_read_sync_write_bulk_read(sdk, chain3):
    port, ph = sdk
    gsw = GroupSyncWrite(port, ph, 112, 4)
    for i in (1, 2, 3):
        gsw.addParam(i, [10 * i, 0, 0, 0])
    assert gsw.txPacket() == COMM_SUCCESS
    chain3.sync()
    assert [chain3.get(i, "Profile Velocity") for i in (1, 2, 3)] == [10, 20, 30]
    gsr = GroupSyncRead(port, ph, 112, 4)
    for i in (1, 2, 3):
        gsr.addParam(i)
    assert gsr.txRxPacket() == COMM_SUCCESS
    assert [gsr.getData(i, 112, 4) for i in (1, 2, 3)] == [10, 20, 30]
    assert gsr.fastSyncRead() == COMM_SUCCESS
    assert [gsr.getData(i, 112, 4) for i in (1, 2, 3)] == [10, 20, 30]
    gbr = GroupBulkRead(port, ph)
    gbr.addParam(1, 132, 4)
    gbr.addParam(3, 7, 1)
    assert gbr.txRxPacket() == COMM_SUCCESS
    assert gbr.getData(1, 132, 4) == 2048 and gbr.getData(3, 7, 1) == 3


def test_fast_sync_read_needs_new_enough_firmware(sdk, chain3):
    port, ph = sdk
    chain3.set_firmware(2, 44)
    gsr = GroupSyncRead(port, ph, 132, 4)
    for i in (1, 2, 3):
        gsr.addParam(i)
    assert gsr.fastSyncRead() != COMM_SUCCESS
    assert gsr.txRxPacket() == COMM_SUCCESS


def test_status_return_level(sdk, chain3):
    port, ph = sdk
    assert ph.write1ByteTxRx(port, 3, 68, 1) == (COMM_SUCCESS, 0)  # reply still sent at level 2
    assert ph.write1ByteTxRx(port, 3, 65, 1)[0] == COMM_RX_TIMEOUT  # writes: no reply now
    assert chain3.get(3, "LED") == 1
    assert ph.read1ByteTxRx(port, 3, 65)[:2] == (1, COMM_SUCCESS)  # reads still answer
    ph.write1ByteTxOnly(port, 3, 68, 0)
    assert ph.read1ByteTxRx(port, 3, 65)[1] == COMM_RX_TIMEOUT
    assert ph.ping(port, 3)[1] == COMM_SUCCESS  # ping always answers


def test_alert_bit_hardware_error_and_reboot(sdk, chain3):
    port, ph = sdk
    ph.write1ByteTxRx(port, 2, 64, 1)
    chain3.hardware_error(2, "overload")
    _, res, err = ph.read1ByteTxRx(port, 2, 70)
    assert res == COMM_SUCCESS and err & 0x80
    assert ph.read1ByteTxRx(port, 2, 70)[0] == 0x20
    assert chain3.get(2, "Torque Enable") == 0  # Shutdown includes overload
    assert ph.write1ByteTxRx(port, 2, 64, 1)[1] & 0x7F == 1  # refused until reboot
    assert ph.reboot(port, 2) == (COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 2, 70) == (0, COMM_SUCCESS, 0)


def test_motion_toward_the_goal_at_profile_velocity(sdk, chain3):
    port, ph = sdk
    ph.write4ByteTxRx(port, 2, 112, 100)  # 100 * 0.229 rpm = 2.397 rad/s = 1562.6 ticks/s
    ph.write1ByteTxRx(port, 2, 64, 1)
    t0 = time.monotonic()
    ph.write4ByteTxRx(port, 2, 116, 3000)
    time.sleep(0.3)
    pos = ph.read4ByteTxRx(port, 2, 132)[0]
    elapsed = time.monotonic() - t0
    assert abs(pos - (1000 + 1562.6 * elapsed)) < 40
    assert to_signed(ph.read4ByteTxRx(port, 2, 128)[0], 4) == 100
    time.sleep(1.2)
    assert ph.read4ByteTxRx(port, 2, 132)[0] == 3000
    assert ph.read1ByteTxRx(port, 2, 122)[0] == 0  # Moving


def test_bus_watchdog_stops_a_servo_whose_host_falls_silent(sdk, chain3):
    port, ph = sdk
    ph.write4ByteTxRx(port, 2, 112, 20)
    ph.write1ByteTxRx(port, 2, 64, 1)
    ph.write1ByteTxRx(port, 2, 98, 5)  # 100 ms
    ph.write4ByteTxRx(port, 2, 116, 4000)
    time.sleep(0.4)
    pos = chain3.get(2, "Present Position")
    assert chain3.get(2, "Bus Watchdog") == -1
    assert 1000 < pos < 1000 + 313 * 0.2  # stopped ~0.1 s after the last packet
    assert ph.write4ByteTxRx(port, 2, 116, 1500)[1] == 4  # goals refused until cleared
    assert ph.write4ByteTxRx(port, 2, 104, 10)[1] == 4  # Goal Velocity too
    assert ph.write2ByteTxRx(port, 2, 100, 50)[1] == 4  # and Goal PWM
    assert ph.write1ByteTxRx(port, 2, 98, 0xFF)[1] == 4  # the host cannot write -1
    assert ph.read1ByteTxRx(port, 2, 98)[0] == 0xFF  # still tripped
    assert ph.write4ByteTxRx(port, 2, 112, 30) == (COMM_SUCCESS, 0)  # non-goal RAM: fine
    assert ph.write1ByteTxRx(port, 2, 98, 0) == (COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 2, 116, 1500) == (COMM_SUCCESS, 0)


def test_bus_watchdog_sleeps_with_torque_off_and_is_fed_by_any_instruction(sdk, chain3):
    port, ph = sdk
    ph.write1ByteTxRx(port, 2, 98, 5)  # 100 ms, torque off: the watchdog does not run
    time.sleep(0.15)
    assert chain3.get(2, "Bus Watchdog") == 5
    ph.write1ByteTxRx(port, 2, 64, 1)
    for _ in range(4):  # reads every 50 ms keep it fed
        time.sleep(0.05)
        assert ph.read4ByteTxRx(port, 2, 132)[1] == COMM_SUCCESS
    assert chain3.get(2, "Bus Watchdog") == 5
    time.sleep(0.15)
    assert chain3.get(2, "Bus Watchdog") == -1


def test_servo_answers_only_at_its_baud_rate():
    with Emulator([ServoSpec(1, "XM430-W350", baud_code=1)], mode="thread") as emu:
        port, ph = PortHandler(emu.port), PacketHandler(2.0)
        port.openPort()
        assert port.setBaudRate(1_000_000)
        assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
        assert port.setBaudRate(57600)
        assert ph.ping(port, 1)[1] == COMM_SUCCESS
        assert ph.write1ByteTxRx(port, 1, 8, 3) == (COMM_SUCCESS, 0)  # -> 1 Mbps
        assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
        port.setBaudRate(1_000_000)
        assert ph.ping(port, 1)[1] == COMM_SUCCESS
        assert not port.setBaudRate(4_500_000)  # the SDK refuses 4.5 Mbps
        port.closePort()


def test_faults_drop_and_corrupt_replies(sdk, chain3):
    port, ph = sdk
    chain3.set_faults(drop_rate=1.0)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    chain3.set_faults(corrupt_rate=1.0)
    assert ph.ping(port, 1)[1] != COMM_SUCCESS
    chain3.set_faults()
    chain3.silence(1)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    chain3.silence(1, False)
    assert ph.ping(port, 1)[1] == COMM_SUCCESS
    stats = chain3.stats()
    assert stats["dropped"] >= 1 and stats["corrupted"] >= 1


@pytest.mark.parametrize("mode", ["process"])
def test_emulator_in_its_own_process(mode):
    with Emulator([ServoSpec(4, "XM430-W350")], mode=mode) as emu:
        port, ph = PortHandler(emu.port), PacketHandler(2.0)
        port.openPort()
        port.setBaudRate(1_000_000)
        assert ph.ping(port, 4) == (1020, COMM_SUCCESS, 0)
        emu.hardware_error(4, "overheating")
        assert ph.read1ByteTxRx(port, 4, 70)[0] == 0x04
        assert emu.get(4, "Present Temperature") > 80
        port.closePort()


def test_time_the_emulator_could_not_listen_is_not_host_silence():
    """A loaded machine can keep the emulator from running while the host's packets wait
    in the pty; a real servo would have heard them. Credited time does not trip the Bus
    Watchdog; real silence after it still does."""
    from robodress.hal.dynamixel.emulator.servo import EmulatedServo

    servo = EmulatedServo(ServoSpec(1, "XM430-W350", 2048), 0.0)
    assert servo.write(64, bytes([1])) == 0  # torque on
    assert servo.write(98, bytes([5])) == 0  # Bus Watchdog 100 ms
    servo.touch(0.0)
    servo.unobserved(0.15)  # the emulator was kept from running for 150 ms
    servo.update(0.2)
    assert servo.get("Bus Watchdog") == 5  # 50 ms of observed silence: fine
    servo.update(0.26)
    assert servo.get("Bus Watchdog") == -1  # 110 ms of observed silence: tripped


def test_only_a_late_wake_up_with_packets_waiting_is_credited():
    from robodress.hal.dynamixel.emulator.server import LATE_SLACK_S, unobserved_time

    assert unobserved_time(0.008, 0.01, True) == 0.0  # on time
    assert unobserved_time(0.2, 0.01, True) == pytest.approx(0.19 - LATE_SLACK_S)
    assert unobserved_time(0.2, 0.01, False) == 0.0  # the host was silent: that counts


def test_two_servos_on_one_id_obey_together_and_answer_on_top_of_each_other():
    from dynamixel_sdk import COMM_RX_CORRUPT

    from robodress.hal.dynamixel.emulator.chain import collide

    assert collide([b"\xff\x0f", b"\xff\x0f"]) == b"\xff\x0f"  # the same bytes read as one
    assert collide([b"\xff\x0f", b"\x3c\xf0", b""]) == b"\x3c\x00"  # a wired AND elsewhere
    specs = [ServoSpec(1, "XM430-W350", 1000), ServoSpec(1, "XM430-W350", 3000),
             ServoSpec(2, "XM430-W350", 2000)]
    with Emulator(specs, mode="thread") as emu:
        port = PortHandler(emu.port)
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = PacketHandler(2.0)
        try:
            assert ph.ping(port, 1) == (1020, COMM_SUCCESS, 0)  # same model: the pings agree
            assert ph.read4ByteTxRx(port, 1, 132)[1] == COMM_RX_CORRUPT  # the positions do not
            assert ph.write1ByteTxRx(port, 1, 64, 1)[1] == COMM_SUCCESS
            log = emu.torque_log()
            assert [v for _, v in log[1]] == [1, 1] and log[2] == []  # both servos on id 1
            # Renumbering a servo onto an id in use makes a pair; no servo vanishes.
            assert ph.write1ByteTxRx(port, 2, 7, 1)[1] == COMM_SUCCESS
            assert emu.ids() == [1] and ph.ping(port, 2)[1] == COMM_RX_TIMEOUT
            assert ph.read4ByteTxRx(port, 1, 132)[1] == COMM_RX_CORRUPT
        finally:
            port.closePort()
