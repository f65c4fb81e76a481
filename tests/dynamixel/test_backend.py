"""DynamixelBackend on the emulated bus: start-up, cycle, faults and safe stops."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from robodress.errors import HardwareError
from robodress.hal.dynamixel.backend import DynamixelBackend
from robodress.hal.dynamixel.bus import DynamixelBus
from robodress.hal.dynamixel.emulator import Emulator
from robodress.hal.dynamixel.emulator.rig import (
    REFERENCE_CONFIG,
    emulated_backend,
    specs_for_config,
)
from robodress.hal.dynamixel.registers import control_table
from robodress.hal.dynamixel.safety_layer import ServoFaultError

DT = 0.02


@pytest.fixture
def make(rig):
    """Factory of (backend, emulator); emulators are stopped at teardown.

    The emulator runs in its own process, as servos run on their own chips: in the
    host's process it shares the GIL, and the timing tests here (detection within two
    periods, retries within the Bus Watchdog) failed 3 runs in 6 on a noisy machine.
    """
    emus = []

    def _make(config_path=None, q=None, **kw):
        be, emu = emulated_backend(rig, config_path, q=q, mode="process", **kw)
        emus.append(emu)
        return be, emu

    yield _make
    for e in emus:
        e.stop()


def variant(tmp_path, **changes):
    """A copy of the reference config with top-level or safety fields changed."""
    cfg = yaml.safe_load(REFERENCE_CONFIG.read_text())
    cfg["calibration"] = str(REFERENCE_CONFIG.parent / cfg["calibration"])
    for k, v in changes.items():
        if k in cfg["safety"]:
            cfg["safety"][k] = v
        else:
            cfg[k] = v
    path = tmp_path / "variant.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def ticks_of(emu, be, register="Present Position"):
    return np.array([emu.get(i, register) for i in be.ids])


def test_start_up_writes_goal_equal_present_before_torque_on(make, rig):
    be, emu = make()
    emu.force(14, "Goal Position", 3900)  # a stale goal far away
    before = ticks_of(emu, be)
    with be:
        assert np.all(ticks_of(emu, be, "Torque Enable") == 1)
        assert np.array_equal(ticks_of(emu, be, "Goal Position"), before)
        for _ in range(3):
            be.wait_for_tick()
        assert np.abs(ticks_of(emu, be) - before).max() <= 1
        assert np.allclose(be.read_state().q, rig.home, atol=2e-3)


def test_connect_configures_the_servos(make, rig, ref_config):
    be, emu = make()
    with be:
        unit = control_table("XM430-W350").velocity_unit
        assert emu.get(14, "Operating Mode") == 4
        assert emu.get(14, "Return Delay Time") == 1
        assert emu.get(14, "Profile Velocity") == int(rig.v_max[10] / unit)
        assert emu.get(14, "Profile Acceleration") > 0
        assert emu.get(14, "Bus Watchdog") == 5  # 100 ms
        assert emu.get(7, "Homing Offset") == -150  # applied in the servo for the clamp
        assert emu.get(14, "Indirect Address 1") == 132
        assert be.fast_sync_read and be.layout.mode == "indirect"


def test_eeprom_is_changed_with_torque_off(make, rig):
    be, emu = make()
    emu.force(3, "Torque Enable", 1)
    with be:
        assert emu.get(3, "Operating Mode") == 4 and emu.get(3, "Torque Enable") == 1


def test_goals_stay_within_limits_and_the_speed_window(make, rig, ref_config):
    be, emu = make()
    rng = np.random.default_rng(1)
    with be:
        emu.goal_log()
        for _ in range(25):
            be.send_positions(rig.random_configuration(rng) * 3.0)
            be.wait_for_tick()
    emu.sync()
    log = emu.goal_log()
    tm = ref_config.tick_map()
    lo, hi = np.sort(np.stack([tm.to_ticks(be.limits.q_min), tm.to_ticks(be.limits.q_max)]), 0)
    step = tm.delta_ticks(be.limits.v_max * DT) + 1
    for k, i in enumerate(be.ids):
        goals = np.array([t for _, t in log[i]])
        assert len(goals) >= 25
        assert np.all(goals >= lo[k] - 1) and np.all(goals <= hi[k] + 1)
        assert np.all(np.abs(np.diff(goals)) <= step[k])


def test_hardware_error_stops_every_servo_within_one_period(make, rig):
    be, emu = make()
    with be:
        q = be.read_state().q
        target = q.copy()
        target[rig.joint_index("r_elbow")] += 0.3
        be.send_positions(target)
        be.wait_for_tick()
        t_fault = emu.hardware_error(4, "overload")
        with pytest.raises(ServoFaultError) as info:
            be.send_positions(target)
            be.wait_for_tick()
        stopped = be.events[-1]
        # Seen by the first state read after the fault (at most one period later) and acted
        # on in that same cycle: fault -> stop within one period plus one bus read.
        assert stopped.kind == "stop" and stopped.time - t_fault <= DT + 0.006
        assert "servo 4 (l_elbow, XM430-W350): overload error (Hardware Error Status 0x20)" in str(
            info.value)
        end = time.monotonic() + 0.3  # a moving servo needs its braking distance to settle
        while True:
            goals, present = ticks_of(emu, be, "Goal Position"), ticks_of(emu, be)
            if np.abs(goals - present).max() <= 2 or time.monotonic() > end:
                break
            time.sleep(0.01)
        assert np.abs(goals - present).max() <= 2  # everyone holds where it is
        assert emu.get(4, "Torque Enable") == 0  # the servo's own Shutdown
        with pytest.raises(ServoFaultError):
            be.send_positions(target)
        be.wait_for_tick()  # ticks go on (state is still read) while stopped
        be.reboot()
        assert be.stop_report is None and emu.get(4, "Hardware Error Status") == 0
        assert emu.get(4, "Torque Enable") == 1
        report = be.send_positions(be.read_state().q)
        assert not report.held


def test_a_hardware_error_is_caught_in_its_cycle_even_when_every_state_read_is_lost(
        make, rig, tmp_path):
    # 10 Hz (and a watchdog longer than the period): room in the tick for the whole
    # fallback (pings, then the status read) even when a loaded machine slows the
    # emulator's replies; at 25 Hz a CI run once ran out of tick before the last status
    # read ("Hardware Error Status not read").
    cfg = variant(tmp_path, read_retries=0, control_rate_hz=10, watchdog_ms=300)
    be, emu = make(cfg, slack_ms=3.0)
    with be:
        q = be.read_state().q
        for _ in range(12):  # enough replies for the measured timeouts
            be.send_positions(q)
            be.wait_for_tick()
        emu.hardware_error(12, "overload")
        emu.drop_next_replies(2)  # the state's Fast Sync Read and the probe's ping
        with pytest.raises(ServoFaultError) as info:
            be.wait_for_tick()
        assert "servo 12 (r_shoulder_roll, XM540-W270): overload error" in str(info.value)
        steps = [step[2] for step in be.bus_trace[-1]["steps"]]
        # On a quiet machine exactly these three; a late reply there adds pings or reads.
        assert steps[:2] == ["group read", "ping"] and "group read" not in steps[2:]
        assert "group read Hardware Error Status" in steps
        be.reboot()
        for _ in range(3):
            be.send_positions(be.read_state().q)
            be.wait_for_tick()
        emu.hardware_error(4, "overheating")
        emu.drop_next_replies(3)  # that status read too: pings find the Alert bit
        with pytest.raises(ServoFaultError) as info:
            be.wait_for_tick()
        assert "servo 4 (l_elbow, XM430-W350): overheating error" in str(info.value)
        steps = [s[2:] for s in be.bus_trace[-1]["steps"]]
        alert = steps.index(("ping", (4,), "status 0x80"))
        # Which error it is is read right after the ping that showed the Alert bit,
        # before the pings of the others: on a slow bus it is all the tick has room for.
        assert steps[alert + 1] == ("read Hardware Error Status", (4,), "0x04")


def test_hardware_error_with_torque_off_configured(make, rig, tmp_path):
    be, emu = make(variant(tmp_path, stop="torque_off"))
    with be:
        be.wait_for_tick()
        emu.hardware_error(12, "input_voltage")
        with pytest.raises(ServoFaultError, match="input voltage error"):
            be.wait_for_tick()
        emu.sync()
        assert np.all(ticks_of(emu, be, "Torque Enable") == 0)


def test_a_silent_servo_is_reported_and_then_stops_the_rig(make, rig):
    be, emu = make(slack_ms=3.0)  # timeouts as on a real bus, so detection fits 2 periods
    with be:
        be.wait_for_tick()
        t_silent = emu.silence(5)
        with pytest.raises(ServoFaultError) as info:
            for _ in range(6):
                be.send_positions(be.read_state().q)
                be.wait_for_tick()
        silent = [e for e in be.events if e.kind == "unresponsive"]
        assert silent and silent[0].ids == (5,) and silent[0].time - t_silent <= 2 * DT
        assert "3 consecutive failed cycles" in str(info.value)
        assert "servo 5 (l_wrist_pitch, XM430-W350): does not answer" in str(info.value)


def test_a_hardware_error_behind_a_silent_servo_is_still_seen(make, rig):
    be, emu = make(slack_ms=3.0)
    with be:
        q = be.read_state().q
        for _ in range(12):  # enough replies for the measured timeouts
            be.send_positions(q)
            be.wait_for_tick()
        emu.silence(5)
        emu.hardware_error(14, "overload")
        with pytest.raises(ServoFaultError) as info:
            be.wait_for_tick()
        assert "servo 14 (r_elbow, XM430-W350): overload error" in str(info.value)
        steps = [(what, ids, out) for _, _, what, ids, out in be.bus_trace[-1]["steps"]]
        assert ("ping", (5,), "lost") in steps
        assert ("group read", (6, 7, 11, 12, 13, 14, 15, 16), "8 answered") in steps


def test_a_failed_read_blocks_the_next_write(make, rig):
    be, emu = make()
    with be:
        q = be.read_state().q
        be.wait_for_tick()
        emu.silence(1)
        be.wait_for_tick()  # this cycle's read fails
        emu.goal_log()
        report = be.send_positions(q + 0.01)
        assert report.held and "write blocked: the last state read failed" in report.reasons[0]
        emu.sync()
        assert all(not v for v in emu.goal_log().values())
        emu.silence(1, False)
        be.wait_for_tick()
        assert not be.send_positions(q).held
        emu.sync()
        assert emu.goal_log()[14]


def test_a_failed_read_brakes_a_moving_goal_inside_the_limits(make, rig):
    be, emu = make()
    elbow = rig.joint_index("r_elbow")
    with be:
        q = be.read_state().q
        target = q.copy()
        target[elbow] += 0.5
        sent = [be.last_command()]
        for _ in range(8):  # speeding up toward the target
            sent.append(be.send_positions(target).q_commanded)
            be.wait_for_tick()
        emu.silence(1)
        be.wait_for_tick()  # this cycle's read fails
        emu.goal_log()
        report = be.send_positions(target)
        assert report.held and report.reasons[0].endswith("; braking")
        sent.append(report.q_commanded)
        emu.sync()
        written = emu.goal_log()[14]
        # The goal went on, slower: a braking step, not a dead stop on the last goal.
        assert len(written) == 1
        tm = be.tick_map
        assert written[0][-1] == int(tm.to_ticks(report.q_commanded)[elbow])
        v = np.diff(np.array(sent)[:, elbow]) / be.control_dt
        assert 0 < v[-1] < v[-2]
        assert np.abs(np.diff(v)).max() <= rig.a_max[elbow] * be.control_dt + 1e-9


def test_a_late_reply_is_not_taken_for_fresh_data(make, rig, tmp_path):
    be, emu = make(variant(tmp_path, read_retries=0))
    with be:
        q = be.read_state().q
        be.wait_for_tick()
        emu.hold_next_reply(2)  # the state read's reply and that of the ping probing servo 1
        be.wait_for_tick()  # no reply: this read fails
        assert be.send_positions(q).held
        be.wait_for_tick()  # the late reply arrives first now: its Realtime Tick is 20 ms old
        report = be.send_positions(q)
        assert report.held and "failed" in report.reasons[0]
        be.wait_for_tick()
        assert not be.send_positions(q).held


def test_dropped_and_corrupted_replies_are_retried(make, rig):
    be, emu = make()
    with be:
        emu.set_faults(drop_rate=0.05, corrupt_rate=0.01)
        q = be.read_state().q
        for _ in range(40):
            be.send_positions(q)
            be.wait_for_tick()
        stats = emu.stats()
        assert stats["dropped"] + stats["corrupted"] > 0 and be.stop_report is None


def test_replies_slower_than_the_learnt_timeout_are_still_heard(make, rig, tmp_path):
    # The packet timeouts are capped from the reply times measured on a fast bus. When
    # the replies become slower than that cap (a loaded host, a slower adapter), every
    # read used to run out its cap, no reply time was measured again, and three failed
    # cycles stopped the rig although each reply came within the full timeout.
    # 10 Hz: room in the tick for a delay over twice the learnt cap (beyond what a retry
    # at the old cap heard) even on a slow machine, where the cap is learnt at 15-20 ms.
    be, emu = make(variant(tmp_path, control_rate_hz=10, watchdog_ms=500), slack_ms=80.0)
    with be:
        q = be.read_state().q
        for _ in range(20):
            be.send_positions(q)
            be.wait_for_tick()
        reader = be._reader  # noqa: SLF001 - the cap is what this test is about
        learnt = reader.timeout_cap_ms()
        p50 = float(np.median(be._latencies_ms))  # noqa: SLF001
        limit = 0.35 * 100.0  # the cap's limit at 10 Hz [ms]: a retry at it hears 2x that
        delay_ms = min(3.0 * learnt, 2.0 * limit - 2.0 * p50 - 3.0)
        assert 2.0 * learnt < delay_ms  # the trap: later than a retry at the cap hears
        assert delay_ms + 2.0 * p50 < reader._full[0].timeout_ms  # noqa: SLF001 - not lost
        emu.set_reply_delay(1e-3 * delay_ms)
        held = 0
        for _ in range(30):
            held += be.send_positions(q).held  # a write is held after a failed read
            be.wait_for_tick()
        assert be.stop_report is None
        assert reader.backoffs >= 1 and reader.timeout_cap_ms() >= learnt
        assert held <= 4  # the state is read again: nearly every cycle writes


def test_temperature_warns_then_stops(make, rig):
    be, emu = make()
    with be:
        emu.force(13, "Present Temperature", 66)
        be.wait_for_tick()
        assert any(e.kind == "warning" and "servo 13" in e.detail for e in be.events)
        emu.force(13, "Present Temperature", 75)
        with pytest.raises(ServoFaultError, match="temperature 75"):
            be.wait_for_tick()


@pytest.mark.parametrize("how", ["ctrl_c", "exception", "normal"])
def test_every_exit_ends_in_the_safe_stop(make, rig, how):
    be, emu = make()
    j = rig.joint_index("r_elbow")
    with pytest.raises((KeyboardInterrupt, RuntimeError)) if how != "normal" else _nothing():
        with be:
            q = be.read_state().q
            for _ in range(5):
                be.send_positions(q + np.eye(rig.nq)[j] * 0.2)
                be.wait_for_tick()
            if how == "ctrl_c":
                be._sleep = _interrupt  # Ctrl-C while waiting for the tick
                be.wait_for_tick()
            elif how == "exception":
                raise RuntimeError("controller bug")
    assert not be.connected
    time.sleep(0.15)  # the arm settles on the held goal
    goal, pos = emu.get(14, "Goal Position"), emu.get(14, "Present Position")
    assert abs(goal - pos) <= 2 and emu.get(14, "Torque Enable") == 1


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _interrupt(seconds):
    raise KeyboardInterrupt


def test_a_vanished_port_raises_and_names_the_watchdog(make, rig):
    be, emu = make()
    with be:
        be.wait_for_tick()
        emu.vanish()
        time.sleep(0.02)
        with pytest.raises(ServoFaultError, match="Bus Watchdog"):
            be.wait_for_tick()


def test_the_watchdog_stops_the_servos_when_the_host_process_dies(rig, ref_config):
    with Emulator(specs_for_config(ref_config, rig.home), mode="thread") as emu:
        script = (
            "import sys, numpy as np\n"
            "from robodress.model import load_rig\n"
            "from robodress.hal.dynamixel.config import load_hw_config\n"
            "from robodress.hal.dynamixel.backend import DynamixelBackend\n"
            "from robodress.hal.dynamixel.bus import DynamixelBus\n"
            "rig = load_rig()\n"
            f"cfg = load_hw_config({str(REFERENCE_CONFIG)!r}, rig)\n"
            f"be = DynamixelBackend(rig, cfg, bus=DynamixelBus({emu.port!r}, latency_ms=0.5,"
            " slack_ms=6))\n"
            "be.connect()\n"
            "q = be.read_state().q\n"
            "for k in range(100000):\n"
            "    q[10] = 1.2 + 0.8 * np.sin(k * 0.02)\n"
            "    be.send_positions(q)\n"
            "    be.wait_for_tick()\n"
            "    if k == 10: print('moving', flush=True)\n"
        )
        host = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
        try:
            assert host.stdout.readline().strip() == "moving"
            os.kill(host.pid, signal.SIGKILL)
        finally:
            host.wait()
        time.sleep(0.3)
        p1 = emu.get(14, "Present Position")
        time.sleep(0.1)
        assert emu.get(14, "Bus Watchdog") == -1
        assert emu.get(14, "Present Position") == p1 and emu.get(14, "Torque Enable") == 1


def test_a_bus_watchdog_trip_is_reported_not_ignored_and_rearm_recovers(make, rig):
    be, emu = make()
    with be:
        q = be.read_state().q
        j = rig.joint_index("r_elbow")
        for _ in range(3):
            be.send_positions(q)
            be.wait_for_tick()
        time.sleep(0.15)  # the host falls silent for longer than the 100 ms watchdog
        assert emu.get(14, "Bus Watchdog") == -1
        rejected = emu.stats()["rejected_writes"]
        with pytest.raises(ServoFaultError) as info:
            be.wait_for_tick()
        text = str(info.value)
        assert "Bus Watchdog tripped" in text and "rearm()" in text
        assert "servo 14 (r_elbow, XM430-W350): Bus Watchdog tripped (reads -1)" in text
        assert {f.kind for f in be.stop_report.faults} == {"watchdog"}
        with pytest.raises(ServoFaultError):  # no goal goes out to servos that ignore it
            be.send_positions(q)
        emu.sync()
        assert emu.stats()["rejected_writes"] - rejected <= len(be.ids)  # the stop's hold only
        be.rearm()
        assert be.stop_report is None and emu.get(14, "Bus Watchdog") == 5
        assert be.events[-1].kind == "rearm" and 14 in be.events[-1].ids
        goal_before, rejected = emu.get(14, "Goal Position"), emu.stats()["rejected_writes"]
        target = be.read_state().q.copy()
        target[j] += 0.05
        for _ in range(10):
            assert not be.send_positions(target).held
            be.wait_for_tick()
        emu.sync()
        assert emu.get(14, "Goal Position") - goal_before > 10  # goals are taken again
        assert emu.stats()["rejected_writes"] == rejected


def test_fast_sync_read_falls_back_and_block_reads_work(make, rig, tmp_path, ref_config):
    be, emu = make(variant(tmp_path, state_read="block"))
    emu.set_firmware(11, 44)
    with be:
        assert not be.fast_sync_read and be.layout.mode == "block" and be.layout.size == 77
        be.wait_for_tick()
        assert np.allclose(be.read_state().q, rig.home, atol=2e-3)


def test_gripper_closes_and_opens(make, rig, ref_config):
    be, emu = make()
    j = rig.joint_index("l_clamp")
    with be:
        be.grip("l_clamp", "sleeve_cuff")
        for _ in range(15):
            be.send_positions(be.read_state().q)
            be.wait_for_tick()
        assert be.read_state().q[j] == pytest.approx(ref_config.file.gripper.closed, abs=3e-3)
        be.release("l_clamp")
        for _ in range(25):
            be.send_positions(be.read_state().q)
            be.wait_for_tick()
        assert be.read_state().q[j] == pytest.approx(ref_config.file.gripper.open, abs=3e-3)
        with pytest.raises(HardwareError, match="no gripper"):
            be.grip("r_hand", "sleeve_cuff")


def test_a_missing_servo_at_connect_touches_nothing(make, rig):
    be, emu = make()
    emu.silence(12)
    with pytest.raises(HardwareError, match=r"servos 12 \(r_shoulder_roll\) do not answer"):
        be.connect()
    assert not be.connected
    emu.sync()
    assert all(not v for v in emu.goal_log().values())
    assert all(emu.get(i, "Torque Enable") == 0 for i in be.ids if i != 12)


def test_a_wrong_model_is_refused(rig, ref_config):
    specs = specs_for_config(ref_config, rig.home)
    specs[2].model = "XL430-W250"
    with Emulator(specs, mode="thread") as emu:
        be = DynamixelBackend(rig, ref_config, bus=DynamixelBus(emu.port, slack_ms=10.0))
        with pytest.raises(HardwareError, match="servo 3 .* is a XL430-W250"):
            be.connect()


def test_a_hardware_error_at_connect_needs_an_explicit_reboot(make, rig):
    be, emu = make()
    emu.hardware_error(2, "overheating")
    for _ in range(2):  # no silent recovery
        with pytest.raises(ServoFaultError, match="overheating error"):
            be.connect()
    be.reboot([2])
    with be:
        assert be.read_state().q.shape == (rig.nq,)


def test_joints_outside_their_limits_at_connect_are_refused(make, rig):
    q = rig.home.copy()
    q[3] = -0.3  # l_elbow below 0
    be, emu = make(q=q)
    with pytest.raises(HardwareError, match="l_elbow=-0.3"):
        be.connect()
    assert emu.get(4, "Torque Enable") == 0


def test_no_fallback_when_the_port_is_missing(rig, ref_config):
    be = DynamixelBackend(rig, ref_config, bus=DynamixelBus("/dev/robodress-missing"))
    with pytest.raises(HardwareError, match="cannot open"):
        be.connect()
    assert not be.connected
