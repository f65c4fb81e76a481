"""Bad input as a new user gives it: one line naming the file and field (or the flag), exit 2.

Every case runs the ``robodress`` command line (``main``) on real files in a temporary
folder. Nothing may move: a refused ``robodress sim`` leaves no run folder, and a refused
``robodress run`` on the emulated bus switches no torque on and writes no goal.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from robodress.cli import main
from robodress.control.tasks import TASKS_DIR

from .conftest import FAST, config_copy
from .test_hil import SHORT_TASK

SLEEVE = (TASKS_DIR / "sleeve.yaml").read_text()
GRIP = "{effector: l_clamp, feature: armhole, arc_deg: 140}"

#: name -> (text replaced in sleeve.yaml, its replacement, what the one line must say)
BAD_TASKS: dict[str, tuple[str, str, list[str]]] = {
    "stretch anchor": (
        "anchor: l_clamp", "anchor: l_clampx", ["actions[2].anchor: unknown site 'l_clampx'"]
    ),
    "pose out of range": (
        "r_elbow: 0.68", "r_elbow: 9.0", ["poses.dress.r_elbow: 9 rad lies outside the joint's"]
    ),
    "pose NaN": (
        "r_elbow: 0.68", "r_elbow: .nan", ["poses.dress.r_elbow: Input should be a finite number"]
    ),
    "pose infinite": ("r_elbow: 0.68", "r_elbow: -.inf", ["poses.dress.r_elbow: Input should be"]),
    "pose joint": ("r_elbow: 0.68", "r_elbowx: 0.68", ["poses.dress.r_elbowx: unknown joint"]),
    "grip effector": (
        GRIP, GRIP.replace("l_clamp", "l_clampx"), ["grips[0].effector: unknown effector"]
    ),
    "grip without a gripper": (
        GRIP, GRIP.replace("l_clamp", "r_hand"), ["grips[0].effector: r_hand has no gripper"]
    ),
    "grip feature": (
        GRIP, GRIP.replace("armhole", "armholex"), ["grips[0].feature: unknown garment feature"]
    ),
    "grip the scene does not build": (
        GRIP, GRIP.replace("armhole", "cuff"), ["grips[0]: the sleeve scene builds only the grip"]
    ),
    "release effector": (
        "{type: release, effector: l_clamp}",
        "{type: release, effector: l_clampx}",
        ["actions[6].effector: unknown effector 'l_clampx'"],
    ),
    "approach target": (
        "target: armhole_target, distance",
        "target: armhole_targetx, distance",
        ["actions[0].target: unknown garment feature"],
    ),
    "drag node": (
        "along: [r_wrist_pitch,", "along: [r_wrist_pitchx,", ["actions[4].along[0]: unknown path"]
    ),
    "drag offset_from": (
        "offset_from: armhole", "offset_from: collar", ["actions[4].offset_from: unknown garment"]
    ),
    "success limb": (
        "limb: [r_wrist_pitch,", "limb: [r_wrist_pitchx,", ["success.limb[0]: unknown limb point"]
    ),
    "success limb of one point": (
        "limb: [r_wrist_pitch, r_elbow, r_shoulder_pitch]",
        "limb: [r_elbow]",
        ["success.limb: List should have at least 2 items"],
    ),
    "success feature": (
        "success:\n  feature: armhole",
        "success:\n  feature: armholex",
        ["success.feature: unknown garment feature 'armholex'"],
    ),
    "resolution": ("n_vertices: 528", "n_vertices: 50", ["garment.n_vertices: Input should be"]),
    "duplicate key": (
        "scene: sleeve\n", "scene: sleeve\nscene: assist\n", ["scene: key given twice (lines"]
    ),
    "duplicate nested key": (
        "r_elbow: 0.68,", "r_elbow: 0.68, r_elbow: 0.7,", ["poses.dress.r_elbow: key given twice"]
    ),
}


def write_bad_task(folder: Path, name: str) -> tuple[Path, list[str]]:
    """The sleeve task with one bad input, and what its refusal must say."""
    old, new, expected = BAD_TASKS[name]
    assert old in SLEEVE, name
    path = folder / f"{name.replace(' ', '_')}.yaml"
    path.write_text(SLEEVE.replace(old, new, 1))
    return path, [path.name, *expected]


def write_bad_encoding(folder: Path, kind: str) -> tuple[Path, list[str]]:
    """The sleeve task as Latin-1 text or with binary bytes."""
    path = folder / f"{kind}.yaml"
    if kind == "latin1":
        path.write_bytes((SLEEVE + "# caf\xe9\n").encode("latin-1"))
        return path, [path.name, "not UTF-8 text (byte 0xe9 on line"]
    path.write_bytes(bytes(range(256)) * 4)
    return path, [path.name, "not a text file"]


def refused(capsys, argv: list[str], expected: list[str]) -> str:
    """Run the CLI; it must exit 2 with one line on stderr holding every ``expected``."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refusals
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for text in expected:
        assert text in err, (text, err)
    return err


@pytest.mark.parametrize("name", sorted(BAD_TASKS))
def test_a_bad_task_is_refused_before_anything_is_built(name, tmp_path, capsys):
    path, expected = write_bad_task(tmp_path, name)
    runs = tmp_path / "runs"
    refused(capsys, ["sim", str(path), "--runs", str(runs)], expected)
    assert not runs.exists()  # no run folder, and no progress bar was drawn (stderr: one line)


@pytest.mark.parametrize("kind", ["latin1", "binary"])
def test_a_task_that_is_not_utf8_text_is_refused(kind, tmp_path, capsys):
    path, expected = write_bad_encoding(tmp_path, kind)
    runs = tmp_path / "runs"
    refused(capsys, ["sim", str(path), "--runs", str(runs)], expected)
    refused(capsys, ["dots", str(path), "--out", str(tmp_path / "dots")], expected)
    assert not runs.exists() and not (tmp_path / "dots").exists()


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--vertices", "0"], "--vertices: Input should be greater than or equal to 200"),
        (["--vertices", "50"], "--vertices: Input should be greater than or equal to 200"),
        (["--vertices", "10000000"], "--vertices: Input should be less than or equal to 8000"),
        (["--seed", "-1"], "argument --seed: must be a non-negative integer, got -1"),
        (["--seed", "1.5"], "argument --seed: must be a non-negative integer"),
        (["--runs", "{file}"], "argument --runs: {file} is a file, not a folder"),
        (["--runs", "{file}/runs"], "argument --runs: {file}/runs lies inside {file}"),
    ],
)
def test_bad_sim_flags_are_refused(flags, expected, tmp_path, capsys):
    file = tmp_path / "a_file"
    file.write_text("")
    argv = ["sim", "sleeve", *(f.format(file=file) for f in flags)]
    if "--runs" not in flags:
        argv += ["--runs", str(tmp_path / "runs")]
    refused(capsys, argv, [expected.format(file=file)])
    assert not (tmp_path / "runs").exists()


def test_dots_out_must_be_a_folder_or_new(tmp_path, capsys):
    file = tmp_path / "dots.csv"
    file.write_text("")
    refused(capsys, ["dots", "sleeve", "--out", str(file)], [f"--out: {file} is a file"])


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--max-seconds", "-5"], "argument --max-seconds: must be > 0, got -5"),
        (["--max-seconds", "0"], "argument --max-seconds: must be > 0, got 0"),
        (["--speed-scale", "0"], "argument --speed-scale: must be in (0, 1], got 0"),
        (["--speed-scale", "1.5"], "argument --speed-scale: must be in (0, 1], got 1.5"),
        (["--speed-scale", "nan"], "argument --speed-scale: must be a finite number"),
        (["--latency-ms", "-3"], "argument --latency-ms: must be >= 0, got -3"),
        (["--slack-ms", "-1"], "argument --slack-ms: must be >= 0, got -1"),
        (["--seed", "-1"], "argument --seed: must be a non-negative integer, got -1"),
        (["--runs", "{file}"], "argument --runs: {file} is a file, not a folder"),
    ],
)
def test_bad_run_flags_exit_2_before_the_port_opens(flags, expected, tmp_path, capsys, rig_bus):
    hw = config_copy(tmp_path, rig_bus.port)
    file = tmp_path / "a_file"
    file.write_text("")
    argv = ["run", "--hw", str(hw), "--task", "sleeve", "--yes", *FAST]
    refused(capsys, argv + [f.format(file=file) for f in flags], [expected.format(file=file)])
    assert_nothing_moved(rig_bus)


def test_verbose_is_accepted_after_the_subcommand(tmp_path, capsys):
    path, expected = write_bad_task(tmp_path, "pose joint")
    refused(capsys, ["sim", str(path), "-v"], expected)  # -v parsed, then the task refused


def test_the_console_script_prints_one_line_and_no_traceback(tmp_path):
    path, expected = write_bad_encoding(tmp_path, "latin1")
    done = subprocess.run(
        [sys.executable, "-m", "robodress.cli", "sim", str(path), "--runs", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    lines = [x for x in done.stderr.splitlines() if not x.startswith(("INFO", "WARNING"))]
    assert len(lines) == 1 and all(t in lines[0] for t in expected), done.stderr
    assert not (tmp_path / "r").exists()


# --- hardware configs and calibrations, refused before the port opens ----------------------
def assert_nothing_moved(emu) -> None:
    """No Torque Enable write of 1 and no Goal Position write reached any servo."""
    torque = emu.torque_log()
    assert all(v == 0 for writes in torque.values() for _, v in writes), torque
    assert all(emu.get(i, "Torque Enable") == 0 for i in emu.ids())
    goals = emu.goal_log()
    assert not any(goals.values()), goals


def _hw_variant(tmp_path: Path, port: str, kind: str) -> tuple[Path, list[str]]:
    hw = config_copy(tmp_path, port)
    cfg = yaml.safe_load(hw.read_text())
    cal = hw.parent / cfg["calibration"]
    if kind == "baud":
        hw.write_text(yaml.safe_dump({**cfg, "baud": 1234567}, sort_keys=False))
        return hw, ["rig.yaml: baud: 1234567 is not a line speed of the servos (valid: 9600,"]
    if kind == "control rate":
        hw.write_text(yaml.safe_dump({**cfg, "control_rate_hz": 500}, sort_keys=False))
        return hw, ["rig.yaml: control_rate_hz: one cycle takes", "of the 2.00 ms period"]
    if kind == "baud too slow for the rate":
        hw.write_text(yaml.safe_dump({**cfg, "baud": 57600}, sort_keys=False))
        return hw, ["rig.yaml: control_rate_hz: one cycle takes", "at 57600 baud", "at 50 Hz"]
    if kind == "duplicate id":
        cfg["joints"][3]["id"] = cfg["joints"][2]["id"]
        hw.write_text(yaml.safe_dump(cfg, sort_keys=False))
        return hw, ["rig.yaml: joints[3].id: id 3 is also used by l_shoulder_yaw"]
    if kind == "duplicate key":
        hw.write_text(hw.read_text() + "baud: 57600\n")
        return hw, ["rig.yaml: baud: key given twice (lines"]
    if kind == "hw_config not UTF-8":
        hw.write_bytes((hw.read_text() + "# caf\xe9\n").encode("latin-1"))
        return hw, ["rig.yaml: not UTF-8 text (byte 0xe9 on line"]
    if kind == "calibration not UTF-8":
        cal.write_bytes((cal.read_text() + "# caf\xe9\n").encode("latin-1"))
        return hw, [f"{cal.name}: not UTF-8 text (byte 0xe9 on line"]
    if kind == "calibration duplicate key":
        cal.write_text(cal.read_text() + "version: 2\n")
        return hw, [f"{cal.name}: version: key given twice"]
    assert kind == "calibration binary"
    cal.write_bytes(bytes(range(256)))
    return hw, [f"{cal.name}: not a text file"]


HW_CASES = [
    "baud",
    "control rate",
    "baud too slow for the rate",
    "duplicate id",
    "duplicate key",
    "hw_config not UTF-8",
    "calibration not UTF-8",
    "calibration duplicate key",
    "calibration binary",
]


@pytest.mark.parametrize("kind", HW_CASES)
def test_a_bad_hw_config_is_refused_at_load(kind, tmp_path, capsys, rig_bus):
    hw, expected = _hw_variant(tmp_path, rig_bus.port, kind)
    runs = tmp_path / "runs"
    task = tmp_path / "short.yaml"
    task.write_text(SHORT_TASK)
    argv = ["run", "--hw", str(hw), "--task", str(task), "--yes", "--runs", str(runs), *FAST]
    refused(capsys, argv, expected)
    assert_nothing_moved(rig_bus)
    assert not runs.exists()


@pytest.mark.parametrize("kind", ["hw_config not UTF-8", "calibration not UTF-8"])
def test_the_tools_refuse_a_file_that_is_not_utf8(kind, tmp_path, capsys, rig_bus):
    from robodress.tools import check, scan

    hw, expected = _hw_variant(tmp_path, rig_bus.port, kind)
    code = check.main(["--hw", str(hw), *FAST])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and all(t in err for t in expected), err
    if kind == "hw_config not UTF-8":
        assert scan.main(["--hw", str(hw), *FAST]) == 2
        assert expected[0] in capsys.readouterr().err
    assert_nothing_moved(rig_bus)


# --- each bad task on the emulated bus: no torque, no goal, no run folder -------------------

@pytest.mark.parametrize("name", sorted(BAD_TASKS))
def test_robodress_run_with_a_bad_task_moves_nothing(name, tmp_path, capsys, rig_bus):
    hw = config_copy(tmp_path, rig_bus.port)
    path, expected = write_bad_task(tmp_path, name)
    runs = tmp_path / "runs"
    argv = ["run", "--hw", str(hw), "--task", str(path), "--yes", "--runs", str(runs), *FAST]
    refused(capsys, argv, expected)
    assert_nothing_moved(rig_bus)
    assert not runs.exists()


def test_the_torque_log_sees_torque_switched_on(rig_bus):
    """The instrument of the checks above: a Torque Enable write of 1 shows."""
    from robodress.hal.dynamixel.bus import DynamixelBus
    from robodress.hal.dynamixel.registers import Register, control_table

    with DynamixelBus(rig_bus.port, latency_ms=0.5, slack_ms=20.0) as bus:
        bus.write(1, control_table("XM540-W270"), Register.TORQUE_ENABLE, 1)
    rig_bus.sync()
    log = rig_bus.torque_log(clear=False)
    assert [v for _, v in log[1]] == [1] and not any(log[i] for i in log if i != 1)
    with pytest.raises(AssertionError):
        assert_nothing_moved(rig_bus)


def test_an_error_found_before_motion_leaves_no_run_folder(tmp_path, capsys, monkeypatch):
    """A valid task whose scene then fails to build: the run folder made for it goes again."""
    import robodress.hal.sim as sim
    from robodress.errors import SimulationError

    def no_scene(*_args, **_kwargs):
        raise SimulationError("the sleeve scene does not compile: (made to fail)")

    monkeypatch.setattr(sim, "build_scene", no_scene)
    runs = tmp_path / "runs"
    refused(capsys, ["sim", "sleeve", "--runs", str(runs)], ["sleeve scene does not compile"])
    assert not runs.exists() or list(runs.iterdir()) == []
