"""Hardware-in-the-loop sessions on the emulated bus: a run to the end, faults, stops, shadow."""

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from robodress.control import hil
from robodress.control.tasks import load_task
from robodress.errors import ConfigError, DependencyError, HardwareError, SafetyError
from robodress.hal.dynamixel.bus import DynamixelBus
from robodress.hal.dynamixel.config import load_hw_config
from robodress.hal.dynamixel.emulator import Emulator
from robodress.hal.dynamixel.emulator.rig import specs_for_config
from robodress.model import MujocoKinematics
from robodress.planning import ObstacleSpheres

from .conftest import config_copy

SHORT_TASK = """
name: short
scene: sleeve
start_pose: start
poses:
  start:
    {l_shoulder_pitch: 0.5, l_shoulder_roll: 0.2, l_shoulder_yaw: 0.0, l_elbow: 1.2,
     l_wrist_pitch: 0.0, l_wrist_roll: 0.0, l_clamp: 0.3,
     r_shoulder_pitch: 0.5, r_shoulder_roll: 0.2, r_shoulder_yaw: 0.0, r_elbow: 1.2,
     r_wrist_pitch: 0.0, r_wrist_roll: 0.0}
  reach: {r_shoulder_pitch: 0.8, r_elbow: 1.0, r_wrist_pitch: 0.3}
actions:
  - {type: track, poses: [reach]}
  - {type: grip, effector: l_clamp, feature: armhole}
  - {type: idle, seconds: 0.3}
  - {type: release, effector: l_clamp}
  - {type: track, poses: [start]}
"""
BUS = {"latency_ms": 0.5, "slack_ms": 15.0}


@pytest.fixture
def session(tmp_path, rig, ref_config):
    """(emulator in its own process, hw_config pointed at it, the short task, the runs root)."""
    with Emulator(specs_for_config(ref_config, rig.home), mode="process") as emu:
        task = tmp_path / "short.yaml"
        task.write_text(SHORT_TASK)
        yield emu, config_copy(tmp_path, emu.port), task, tmp_path / "runs"


def summary_of(runs):
    (path,) = sorted(runs.glob("*/summary.json"))
    return json.loads(path.read_text()), path.parent


def test_a_short_session_runs_to_the_end(session, rig, capsys):
    emu, hw, task, runs = session
    code = hil.run_session(hw, task, None, True, None, None, None, runs_root=runs, **BUS)
    assert code == 0
    s, run_dir = summary_of(runs)
    assert s["completed"] and s["failure"] is None and s["stop_report"] is None
    assert s["speed_scale"] == 0.5 and s["first_session"]  # a rig's first session: half speed
    assert [a["status"] for a in s["actions"]] == ["done"] * 6
    ticks = (run_dir / "ticks.jsonl").read_text().splitlines()
    assert json.loads(ticks[0])["header"]["kind"] == "hil" and len(ticks) == s["ticks"] + 1
    # Every goal written was checked (a tick whose state read failed writes none: held).
    held = sum(json.loads(x)["held"] for x in ticks[1:])
    assert s["shadow"]["refusals"] == 0 and s["shadow"]["checks"] >= s["ticks"] - held
    bus = [json.loads(x) for x in (run_dir / "bus.jsonl").read_text().splitlines()]
    assert len(bus) == s["ticks"] and all(b["hardware_error"] == [] for b in bus)
    failed = (run_dir / "failed_reads.jsonl").read_text().splitlines()
    assert len(failed) == s["failed_reads"]
    config = load_hw_config(hw, rig)
    q_end = config.tick_map().to_rad(np.array([emu.get(i, "Present Position") for i in config.ids]))
    start = load_task(task).poses["start"]
    for name, value in start.items():
        if name != "l_clamp":
            assert abs(q_end[rig.joint_index(name)] - value) < 0.03, name
    text = capsys.readouterr().out
    assert "speed scale 0.5 (first session on this calibration)" in text
    assert "1 track reach" in text and "session done" in text
    # A second session on the same calibration runs at full speed; max_seconds is a normal end.
    assert hil.run_session(hw, task, None, True, 0.4, None, None, runs_root=runs, **BUS) == 0
    second = max(runs.glob("*/summary.json"), key=lambda p: p.stat().st_mtime)
    s2 = json.loads(second.read_text())
    assert s2["speed_scale"] == 1.0 and s2["reason"] == "reached max_seconds=0.4"


def test_reads_that_lost_replies_are_written_to_the_run_folder(session):
    emu, hw, task, runs = session
    emu.set_faults(drop_rate=0.1)
    assert hil.run_session(hw, task, None, True, 1.0, None, None, runs_root=runs, **BUS) == 0
    s, run_dir = summary_of(runs)
    lines = [json.loads(x) for x in (run_dir / "failed_reads.jsonl").read_text().splitlines()]
    assert s["failed_reads"] == len(lines) > 0 and emu.stats()["dropped"] >= len(lines)
    for read in lines:
        assert read["started"] <= read["steps"][0]["t0"] <= read["steps"][-1]["t1"]
        assert read["steps"][0]["what"] == "group read" and read["complete"] in (True, False)


def test_an_injected_hardware_error_stops_safely_and_names_the_servo(session):
    emu, hw, task, runs = session

    def inject():
        time.sleep(1.2)
        emu.hardware_error(14, "overload")

    th = threading.Thread(target=inject)
    th.start()
    code = hil.run_session(hw, task, 1.0, True, None, None, None, runs_root=runs, **BUS)
    th.join()
    assert code == 1
    s, run_dir = summary_of(runs)
    assert not s["completed"] and s["failure"] == "hardware fault"
    assert "servo 14 (r_elbow, XM430-W350): overload error" in s["reason"]
    assert "servo 14 (r_elbow, XM430-W350): overload error" in s["stop_report"]
    assert any(e["kind"] == "stop" and e["ids"] == [14] for e in s["events"])
    log_text = (run_dir / "session.log").read_text()
    assert "servo 14 (r_elbow, XM430-W350): overload error" in log_text
    before = emu.goal_log()
    time.sleep(0.2)
    assert all(not v for v in emu.goal_log().values())  # nothing written after the stop
    assert any(before.values())


def test_the_stop_key_ends_in_a_safe_stop(session):
    emu, hw, task, runs = session
    stop = threading.Event()
    threading.Timer(0.8, stop.set).start()
    code = hil.run_session(
        hw, task, 1.0, True, None, None, None, runs_root=runs, stop_event=stop, **BUS
    )
    assert code == hil.EXIT_OPERATOR
    s, _ = summary_of(runs)
    assert s["failure"] == "safety stop" and s["reason"] == "stopped by the operator"
    assert all(emu.get(i, "Torque Enable") == 1 for i in (1, 14))  # held, not dropped


def test_refusals_before_anything_moves(session, tmp_path):
    emu, hw, task, runs = session
    with pytest.raises(ConfigError, match="(approach|align) needs a cloth observation"):
        hil.run_session(
            hw, "sleeve", 1.0, True, None, None, None, runs_root=runs, twin=False, **BUS
        )
    camera = tmp_path / "camera.yaml"
    camera.write_text(SHORT_TASK + "cloth_source: camera\n")
    # The reference config has an OAK entry; none is plugged in here: refused, nothing moved.
    with pytest.raises((HardwareError, DependencyError), match="OAK|camera"):
        hil.run_session(hw, camera, 1.0, True, None, None, None, runs_root=runs, **BUS)
    assert all(emu.get(i, "Torque Enable") == 0 for i in (1, 14))
    raw = yaml.safe_load(Path(hw).read_text())
    raw.pop("camera")
    no_camera = tmp_path / "no_camera.yaml"
    no_camera.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="no camera entry"):
        hil.run_session(no_camera, camera, 1.0, True, None, None, None, runs_root=runs, **BUS)
    assert (
        hil.run_session(
            hw, task, 1.0, False, None, None, None, runs_root=runs, confirm=lambda _q: False, **BUS
        )
        == hil.EXIT_OPERATOR
    )
    emu.silence(16)
    with pytest.raises(HardwareError, match=r"servo 16 \(r_wrist_roll\) does not answer"):
        hil.run_session(hw, task, 1.0, True, None, None, None, runs_root=runs, **BUS)
    assert all(not v for v in emu.goal_log().values()) and not runs.exists()
    assert emu.get(1, "Torque Enable") == 0


def colliding_and_clear(rig, kin):
    """A pose whose spheres overlap by > 1 cm and a clear pose near it (same segment)."""
    rng = np.random.default_rng(1)
    while True:
        bad = rig.random_configuration(rng)
        if kin.min_sphere_clearance(bad) < -0.01:
            break
    good = rig.home
    lo, hi = 0.0, 1.0  # bisect for the pose 5 mm clear
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if kin.min_sphere_clearance(good + mid * (bad - good)) > 0.005:
            lo = mid
        else:
            hi = mid
    return bad, good + lo * (bad - good)


def test_the_shadow_refuses_a_colliding_pose_and_holds_the_last_one(rig, ref_config, tmp_path):
    kin = MujocoKinematics(rig)
    bad, near = colliding_and_clear(rig, kin)
    shadow = hil.ShadowCheck(rig, kin, ObstacleSpheres.empty())
    shadow.check(near)
    with pytest.raises(SafetyError, match="shadow: the commanded pose puts"):
        shadow.check(bad)
    with Emulator(specs_for_config(ref_config, near), mode="process") as emu:
        hw = config_copy(tmp_path, emu.port)
        config = load_hw_config(hw, rig)
        bus = DynamixelBus(emu.port, config.file.baud, **BUS)
        be = hil.HilBackend(
            rig, config, hil.ShadowCheck(rig, kin, ObstacleSpheres.empty()), bus=bus
        )
        with be, pytest.raises(SafetyError, match="mm into each other"):
            for _ in range(400):
                be.send_positions(bad)
                be.wait_for_tick()
        sent = be.last_command()
        assert kin.min_sphere_clearance(sent) >= -hil.SHADOW_TOLERANCE
        ticks = config.tick_map().to_ticks(sent)
        assert [emu.get(i, "Goal Position") for i in config.ids] == ticks.tolist()


def test_the_body_is_an_obstacle_too(rig):
    kin = MujocoKinematics(rig)
    c = kin.sphere_centers(rig.home)[5]
    shadow = hil.ShadowCheck(rig, kin, ObstacleSpheres(c[None], np.array([0.03])))
    gap, parts = shadow.clearance(rig.home)
    assert gap < -0.03 and parts.endswith("and the body")


def test_the_keep_alive_feeds_the_watchdog_while_the_controller_computes(session, rig):
    emu, hw, _, _ = session
    config = load_hw_config(hw, rig)
    for keepalive in (True, False):
        bus = DynamixelBus(emu.port, config.file.baud, **BUS)
        be = hil.HilBackend(
            rig,
            config,
            hil.ShadowCheck(rig, MujocoKinematics(rig), ObstacleSpheres.empty()),
            bus=bus,
            keepalive=keepalive,
        )
        with be:
            be.wait_for_tick()
            time.sleep(0.35)  # a long plan: 3.5 watchdog periods without a tick
            tripped = emu.get(14, "Bus Watchdog") == -1
        assert tripped is not keepalive
        assert (be.keepalive_cycles > 5) is keepalive


def test_plan_times():
    v, a = np.array([1.0, 2.0]), np.array([4.0, 4.0])
    assert hil.min_time(np.array([1.0, 0.0]), v, a) == pytest.approx(1.25)
    assert hil.min_time(np.array([0.0, 0.25]), v, a) == pytest.approx(0.5)


@pytest.mark.slow
def test_the_sleeve_task_runs_to_the_end_with_the_twin_in_lockstep(session, capsys):
    emu, hw, _, runs = session
    code = hil.run_session(hw, "sleeve", 1.0, True, None, None, None, runs_root=runs, **BUS)
    s, run_dir = summary_of(runs)
    assert code == 0, s["reason"]
    kinds = [a.type for a in load_task("sleeve").actions]
    assert [a["label"] for a in s["actions"]] == ["0:to_start"] + [
        f"{i}:{k}" for i, k in enumerate(kinds)
    ]
    assert all(a["status"] == "done" for a in s["actions"])
    twin = s["twin"]
    assert {"success", "whole_arm_ratio", "crossed", "pierced", "pose_gap_max"} <= set(twin)
    assert twin["crossed"] and not twin["pierced"]  # the hand went through the armhole
    assert s["keepalive_cycles"] > 0 and s["shadow"]["refusals"] == 0
    ticks = [json.loads(x) for x in (run_dir / "ticks.jsonl").read_text().splitlines()[1:]]
    assert [r["tick"] for r in ticks] == list(range(len(ticks))) and len(ticks) == s["ticks"]
    assert "cloth: the twin's, in lockstep" in capsys.readouterr().out


def test_main_run_maps_errors_to_exit_codes(session, capsys):
    import argparse

    emu, hw, task, runs = session
    parser = argparse.ArgumentParser()
    hil.add_run_arguments(parser)
    base = ["--hw", str(hw), "--runs", str(runs), "--latency-ms", "0.5", "--slack-ms", "15"]
    args = parser.parse_args([*base, "--task", "no_such_task", "--yes"])
    assert hil.main_run(args) == 2
    assert "unknown task 'no_such_task'" in capsys.readouterr().err
    emu.silence(3)
    args = parser.parse_args([*base, "--task", str(task), "--yes", "--speed-scale", "1"])
    assert hil.main_run(args) == 1
    assert "servo 3 (l_shoulder_yaw) does not answer" in capsys.readouterr().err


def commands_of(run_dir):
    """The run's tick records, after checking them again from the file: limits kept."""
    from robodress.control.ticklog import check_ticklog, read_ticklog

    path = run_dir / "ticks.jsonl"
    check = check_ticklog(path)
    _, ticks = read_ticklog(path)
    assert check.ok and check.ticks == len(ticks) > 0, check.violations
    assert check.max_accel_ratio <= 1.0 + 1e-3  # the file's rounding (1e-6 rad) aside
    return ticks


def test_an_operator_stop_mid_move_and_the_max_seconds_end_brake_inside_the_limits(
    session, rig
):
    emu, hw, task, runs = session
    config = load_hw_config(hw, rig)
    tm = config.tick_map()
    k = rig.joint_index("r_shoulder_pitch")
    start = emu.get(11, "Goal Position")
    stop = threading.Event()

    def press_stop_mid_move():  # as soon as the reach is well under way
        for _ in range(2000):
            if abs(emu.get(11, "Goal Position") - start) * tm.rad_per_tick[k] > 0.1:
                stop.set()
                return
            time.sleep(0.005)

    watcher = threading.Thread(target=press_stop_mid_move)
    watcher.start()
    code = hil.run_session(
        hw, task, 1.0, True, None, None, None, runs_root=runs, stop_event=stop, **BUS
    )
    watcher.join()
    assert code == hil.EXIT_OPERATOR
    s, run_dir = summary_of(runs)
    assert s["reason"] == "stopped by the operator" and s["give_ways"] == 0
    ticks = commands_of(run_dir)
    ramp = [i for i, t in enumerate(ticks) if t.get("stop") == "safety stop"]
    assert len(ramp) >= 2 and ramp == list(range(ramp[0], len(ticks)))
    q = np.array([t["q_cmd"] for t in ticks])
    v = np.diff(q, axis=0) / rig.control_dt
    assert np.abs(v[ramp[0] - 1]).max() > 0.3  # it was moving when the stop came
    assert np.abs(v[-1]).max() < 1e-6  # and it rests at the end: a ramp, not a dead stop
    # The end at max_seconds, in the middle of the reach: a ramp too.
    assert hil.run_session(hw, task, 1.0, True, 0.5, None, None, runs_root=runs, **BUS) == 0
    latest = max(runs.glob("*/summary.json"), key=lambda p: p.stat().st_mtime).parent
    ticks = commands_of(latest)
    assert [t for t in ticks if t.get("stop") == "max_seconds"]
    q = np.array([t["q_cmd"] for t in ticks])
    assert np.abs(np.diff(q[-2:], axis=0)).max() < 1e-9


def test_a_session_starts_from_where_the_arms_rest(tmp_path, rig, ref_config, capsys):
    """Every servo at raw 2048: arms hanging in contact with the torso, r_elbow out of range."""
    import argparse

    import mujoco

    from robodress.hal.dynamixel.emulator import ServoSpec
    from robodress.hal.dynamixel.registers import BAUD_RATES

    baud = {v: k for k, v in BAUD_RATES.items()}[ref_config.file.baud]
    specs = [ServoSpec(j.dxl_id, j.table.model, 2048 - j.homing_offset, baud, 48, j.homing_offset)
             for j in ref_config.joints]
    with Emulator(specs, mode="process") as emu:
        hw = config_copy(tmp_path, "unused")
        parser = argparse.ArgumentParser()
        hil.add_run_arguments(parser)
        args = parser.parse_args(["--hw", str(hw), "--task", "sleeve", "--yes", "--max-seconds",
                                  "8", "--port", emu.port, "--runs", str(tmp_path / "runs")])
        assert hil.main_run(args) == 0
    out = capsys.readouterr().out
    assert "leave the rest pose (torso and r_upper_arm at -" in out
    s, run_dir = summary_of(tmp_path / "runs")
    assert s["actions"][0]["label"] == "0:leave_rest" and s["actions"][0]["status"] == "done"
    assert s["shadow"]["refusals"] == 0 and s["give_ways"] == 0
    ticks = commands_of(run_dir)
    rest = np.array([t["q_cmd"] for t in ticks if t["action"] == "0:leave_rest"])
    # Measured with raw MuJoCo on the collision geoms (not the shadow's spheres that made
    # the path): the rest pose overlaps, the moves out of it never come closer.
    m = rig.mj_model
    d = mujoco.MjData(m)
    geoms = [g for g in range(m.ngeom) if m.geom_group[g] == 1 and m.geom_bodyid[g] > 0]

    def related(a, b):
        ba, bb = m.geom_bodyid[a], m.geom_bodyid[b]
        return ba == bb or m.body_parentid[ba] == bb or m.body_parentid[bb] == ba

    pairs = [(a, b) for i, a in enumerate(geoms) for b in geoms[i + 1:] if not related(a, b)]

    def gap(q):
        d.qpos[: rig.nq] = q
        mujoco.mj_kinematics(m, d)
        return min(mujoco.mj_geomDistance(m, d, a, b, 0.2, None) for a, b in pairs)

    gaps = np.array([gap(q) for q in rest])
    assert gaps[0] < -0.005 and gaps[-1] > 0.0
    assert np.diff(gaps).min() >= -1e-6
    r_elbow = rig.joint_index("r_elbow")
    assert rest[0, r_elbow] < rig.q_min[r_elbow] <= rest[-1, r_elbow]
    assert np.all(np.diff(rest[:, r_elbow]) >= -1e-12)  # only toward its range
