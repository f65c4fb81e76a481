"""robodress-check: servos, calibration, latency timer and the measured cycle."""

import json

import yaml

from robodress.hal.dynamixel.bus import DynamixelBus
from robodress.hal.dynamixel.registers import Register, control_table
from robodress.tools.check import latency_info, main

from .conftest import FAST


def last_json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_a_ready_rig_passes(hw, capsys, rig):
    assert main(["--hw", str(hw), "--json", "--cycles", "40", *FAST]) == 0
    out = last_json(capsys)
    assert out["ok"] and out["problems"] == []
    assert out["latency"]["note"] == "not an FTDI port (a pseudo-terminal)"
    assert out["calibration"]["exists"] and out["calibration"]["rig"] == "reference_rig"
    q = {s["joint"]: s["q"] for s in out["servos"]}
    for j in rig.joints:
        assert abs(q[j.name] - rig.home[j.index]) < 2e-3
    c = out["cycle"]
    assert c["state_read"] == "indirect" and c["fast_sync_read"] and c["failed_reads"] == 0
    assert 0 < c["read_ms_median"] <= c["read_ms_p95"] < c["cycle_ms"]
    assert c["achievable_hz"] > 50 and c["control_rate_hz"] == 50


def test_problems_are_named(hw, rig_bus, capsys):
    rig_bus.hardware_error(4, "overload")
    rig_bus.silence(16)
    rig_bus.force(12, "Present Position", 2048 + 3000)  # a re-mounted horn
    assert main(["--hw", str(hw), *FAST]) == 1
    text = capsys.readouterr().out
    assert "servo 4 (l_elbow) has a hardware error: overload error" in text
    assert "servo 16 (r_wrist_roll) does not answer at 1000000 baud" in text
    assert "servo 12 (r_shoulder_roll) reads" in text and "outside its limits" in text
    assert "NOT READY: 3 problem(s)" in text


def test_wrong_model_and_lost_servo_offset(hw, rig_bus, capsys):
    cfg = yaml.safe_load(hw.read_text())
    cfg["joints"][2]["model"] = "XM540-W270"  # l_shoulder_yaw is an XM430 on the bus
    cfg["joints"][2]["limits"] = [-1.5, 1.5]
    hw.write_text(yaml.safe_dump(cfg))
    with DynamixelBus(rig_bus.port, latency_ms=0.5, slack_ms=4.0) as bus:
        bus.write(7, control_table("XL430-W250"), Register.HOMING_OFFSET, 0)  # offset lost
    assert main(["--hw", str(hw), "--json", *FAST]) == 2  # the MJCF names XM430 for it
    cfg["joints"][2]["model"] = "XM430-W350"
    hw.write_text(yaml.safe_dump(cfg))
    capsys.readouterr()
    assert main(["--hw", str(hw), "--json", *FAST]) == 0
    out = last_json(capsys)
    assert any(
        "servo 7 (l_clamp): Homing Offset 0, the calibration says -150" in w
        for w in out["warnings"]
    )


def test_missing_calibration_is_a_problem_not_a_crash(hw, capsys):
    (hw.parent / "calibration" / "reference_rig.yaml").unlink()
    assert main(["--hw", str(hw), "--json", *FAST]) == 1
    out = last_json(capsys)
    assert any("run robodress-calibrate" in p for p in out["problems"])
    assert all(s["answered"] for s in out["servos"]) and out["cycle"] == {}


def test_latency_of_a_pty_and_of_an_ftdi_path(rig_bus):
    assert latency_info(rig_bus.port)["ftdi"] is False
    assert "not an FTDI port" in latency_info("/dev/ttyUSB99")["note"]
