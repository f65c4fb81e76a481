"""robodress-calibrate: offsets from a rig posed at known angles, ranges, directions, files."""

import json
import math
import threading
import time

import numpy as np
import pytest
import yaml

from robodress.hal.dynamixel.config import load_hw_config, read_calibration
from robodress.hal.dynamixel.emulator import Emulator, ServoSpec
from robodress.hal.dynamixel.registers import control_table
from robodress.tools import calibration as calib
from robodress.tools.calibrate import main

from .conftest import FAST, config_copy


def last_json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def posed_rig(ref_config, q, offsets, stale_homing=0):
    """Servos whose encoders read the pose ``q`` [rad] under ``offsets`` [ticks]."""
    specs = []
    for j in ref_config.joints:
        t = j.table
        raw = (
            t.zero_ticks
            + offsets[j.joint]
            + round(j.direction * q[j.index] * t.ticks_per_rev / (2 * math.pi))
        )
        specs.append(ServoSpec(j.dxl_id, t.model, raw, 3, 48, stale_homing))
    return Emulator(specs, mode="thread")


def test_a_rig_posed_at_home_gets_the_expected_offsets(tmp_path, rig, ref_config, capsys):
    rng = np.random.default_rng(3)
    offsets = {j.joint: int(rng.integers(-3000, 3000)) for j in ref_config.joints}
    offsets["l_clamp"] = 700  # applied in the servo (the calibration says so)
    with posed_rig(ref_config, rig.home, offsets, stale_homing=250) as emu:
        hw = config_copy(tmp_path, emu.port)
        cal_path = tmp_path / "calibration" / "reference_rig.yaml"
        before = cal_path.read_text()
        assert main(["--hw", str(hw), "--step", "homing", "--yes", "--json", *FAST]) == 0
        out = last_json(capsys)
        assert {k: v["offset"] for k, v in out["joints"].items()} == offsets
        for h in out["homing"]:  # read back within half a tick of the home keyframe
            assert abs(h["q_read"] - rig.home[rig.joint_index(h["joint"])]) <= math.pi / 4096
        assert emu.get(7, "Homing Offset") == -700 and emu.get(4, "Homing Offset") == 0
        assert emu.get(7, "Operating Mode") == 4
        assert all(emu.get(j.dxl_id, "Torque Enable") == 0 for j in ref_config.joints)
    cal = read_calibration(cal_path)
    assert {k: v.offset for k, v in cal.joints.items()} == offsets
    assert cal.joints["l_clamp"].offset_applied == "servo"
    assert cal.joints["l_elbow"].direction == -1 and cal.joints["r_shoulder_pitch"].direction == -1
    assert cal.joints["r_elbow"].range == (-0.05, 2.45)  # kept from the previous file
    assert (tmp_path / "calibration" / "reference_rig.yaml.bak").read_text() == before
    assert load_hw_config(hw, rig).calibration.joints == cal.joints


def test_position_mode_keeps_large_offsets_on_the_host(tmp_path, rig, ref_config, capsys):
    offsets = {j.joint: 0 for j in ref_config.joints} | {"r_elbow": 1500, "r_wrist_pitch": -300}
    with posed_rig(ref_config, rig.home, offsets) as emu:
        hw = config_copy(tmp_path, emu.port, operating_mode="position")
        rc = main(
            ["--hw", str(hw), "--step", "homing", "--offsets", "servo", "--yes", "--json", *FAST]
        )
        out = last_json(capsys)
        assert rc == 1 and len(out["problems"]) == 1
        assert out["problems"][0].endswith(
            "(set operating_mode: extended_position in the hw_config)"
        )
        assert out["joints"]["r_elbow"]["offset_applied"] == "host"
        assert out["joints"]["r_wrist_pitch"]["offset_applied"] == "servo"
        assert any("r_elbow: offset 1500 exceeds" in w for w in out["warnings"])
        assert emu.get(15, "Homing Offset") == 300 and emu.get(14, "Homing Offset") == 0


def test_dry_run_writes_nothing(tmp_path, rig, ref_config, capsys):
    offsets = {j.joint: 40 for j in ref_config.joints}
    with posed_rig(ref_config, rig.home, offsets, stale_homing=9) as emu:
        hw = config_copy(tmp_path, emu.port)
        cal_path = tmp_path / "calibration" / "reference_rig.yaml"
        before = cal_path.read_text()
        assert (
            main(["--hw", str(hw), "--dry-run", "--yes", "--json", "--range-seconds", "0.1", *FAST])
            == 1
        )  # the ranges of a rig that did not move are too short
        out = last_json(capsys)
        assert out["joints"]["l_shoulder_yaw"]["offset"] == 40 and not out["written"]
        assert any("skipped in a dry run" in w for w in out["warnings"])
        assert "a session would refuse this calibration" in out["problems"][0]
        assert cal_path.read_text() == before
        assert not (tmp_path / "calibration" / "reference_rig.yaml.bak").exists()
        assert emu.get(7, "Homing Offset") == 9


class Hand:
    """Moves the joints "by hand": sets each servo's encoder to each pose [rad] in turn, over
    and over, until stopped (so a recording that starts late still sees every pose)."""

    def __init__(self, emu, config, poses, pause=0.03):
        self.emu, self.config, self.poses, self.pause = emu, config, poses, pause
        self.registers = {j.dxl_id: emu.get(j.dxl_id, "Homing Offset") for j in config.joints}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run)

    def run(self):
        tm = self.config.tick_map()
        while not self.stop.is_set():
            for q in self.poses:
                for j, ticks in zip(self.config.joints, tm.to_ticks(q)):
                    encoder = int(ticks) - j.homing_offset
                    self.emu.force(j.dxl_id, "Present Position", encoder + self.registers[j.dxl_id])
                time.sleep(self.pause)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()


def test_ranges_recorded_while_moved_by_hand(hw, rig, rig_bus, ref_config, capsys):
    lo = rig.q_min - 0.03
    hi = rig.q_max + 0.04
    with Hand(rig_bus, ref_config, [rig.home, lo, hi]):
        rc = main(
            ["--hw", str(hw), "--step", "range", "--range-seconds", "0.6", "--yes", "--json", *FAST]
        )
    out = last_json(capsys)
    assert rc == 0, out["problems"]
    cal = read_calibration(hw.parent / "calibration" / "reference_rig.yaml")
    for j in rig.joints:
        a, b = cal.joints[j.name].range
        assert abs(a - lo[j.index]) < 2e-3 and abs(b - hi[j.index]) < 2e-3, j.name
    assert out["warnings"] == [] and out["range"]["samples"] >= 5


def test_a_short_range_is_reported(hw, rig, rig_bus, ref_config, capsys):
    partial = rig.q_max + 0.01
    partial[10] = 1.0  # r_elbow never bent past 1 rad
    with Hand(rig_bus, ref_config, [rig.q_min - 0.01, partial]):
        rc = main(["--hw", str(hw), "--step", "range", "--range-seconds", "0.6", "--json", *FAST])
    out = last_json(capsys)
    assert rc == 1
    assert any(
        w.startswith("r_elbow: the recorded range stops 0.000 rad short of the lower and 1.400")
        for w in out["warnings"]
    )
    assert "joints[10].limits" in out["problems"][0]


def test_direction_check_follows_and_a_no_flips(hw, rig, rig_bus, monkeypatch, capsys):
    answers = iter(["y", "y", "n"])  # start; l_clamp moved right; r_elbow the wrong way
    monkeypatch.setattr("builtins.input", lambda _prompt="": next(answers, "y"))
    rc = main(
        [
            "--hw",
            str(hw),
            "--step",
            "direction",
            "--joints",
            "r_elbow,l_clamp",
            "--direction-step",
            "0.05",
            "--direction-speed",
            "1.5",
            "--json",
            *FAST,
        ]
    )
    out = last_json(capsys)
    assert rc == 0, out["problems"]
    by = {d["joint"]: d for d in out["direction"]}
    assert by["l_clamp"]["follows"] and by["r_elbow"]["follows"]
    assert by["l_clamp"]["hint"].startswith("the gripper")
    assert by["r_elbow"]["hint"].startswith("r_hand_tip moves")
    assert by["r_elbow"]["flipped"] and by["l_clamp"]["confirmed"]
    assert rig_bus.get(7, "Torque Enable") == 0 and rig_bus.get(14, "Torque Enable") == 0
    cal = read_calibration(hw.parent / "calibration" / "reference_rig.yaml")
    assert cal.joints["l_clamp"].direction == 1 and cal.joints["r_elbow"].direction == -1
    old = calib.JointCalibration(offset=16, direction=1, range=(-0.05, 2.45))
    assert cal.joints["r_elbow"] == calib.flipped(old, 1.2, control_table("XM430-W350"))
    assert any("r_elbow: direction flipped to -1" in w for w in out["warnings"])


def test_flip_keeps_the_home_reading_and_mirrors_the_range():
    t = control_table("XM430-W350")
    cal = calib.JointCalibration(offset=-120, direction=1, range=(-0.05, 2.45))
    f = calib.flipped(cal, 1.2, t)
    raw_home = t.zero_ticks + cal.offset + 1.2 / (2 * math.pi / 4096)
    assert calib.angle_of(raw_home, f, t) == pytest.approx(1.2, abs=1e-3)
    assert f.range == pytest.approx((-0.05, 2.45)) and f.direction == -1
    raw = t.zero_ticks + cal.offset + 0.3 / (2 * math.pi / 4096)
    assert calib.angle_of(raw, f, t) == pytest.approx(2.1, abs=1e-3)


def test_offset_for_pose_round_trips():
    t = control_table("XM540-W270")
    for q, d in ((0.7, 1), (-1.3, -1), (2.8, 1)):
        raw = 5000
        off = calib.offset_for_pose(raw, q, d, t)
        cal = calib.JointCalibration(offset=off, direction=d, range=(0, 0))
        assert abs(calib.angle_of(raw, cal, t) - q) <= math.pi / 4096


def test_range_or_direction_need_a_homing_first(tmp_path, rig_bus, capsys):
    hw = config_copy(tmp_path, rig_bus.port)
    (tmp_path / "calibration" / "reference_rig.yaml").unlink()
    assert main(["--hw", str(hw), "--step", "range", "--range-seconds", "0.1", *FAST]) == 2
    assert "run --step homing" in capsys.readouterr().err
    cfg = yaml.safe_load(hw.read_text())
    assert main(["--hw", str(hw), "--joints", "nose", *FAST]) == 2
    assert cfg["port"] == rig_bus.port
