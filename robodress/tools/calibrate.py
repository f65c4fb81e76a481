"""``robodress-calibrate``: homing, range recording and the direction check of a rig.

Steps (``--step``, default ``all``, in this order):

1. ``homing``: torque off, the rig posed by hand at the MJCF ``home`` keyframe; the
   offset of every joint is recorded (see :mod:`robodress.tools.calibration`).
2. ``range``: each joint moved by hand through its whole range (until Enter, or
   ``--range-seconds``); min and max are recorded and compared with the joint's range.
3. ``direction``: each joint steps ``--direction-step`` rad under torque and back; the
   servo must follow the command, and the person confirms the motion matches the
   twin's positive direction (answering no flips the joint's direction).

The calibration file named by the hw_config is then checked together with the
config (as a session would load it) and written atomically, the previous one kept
as ``<name>.bak``. ``--joints`` recalibrates some joints only (a replaced servo);
the others keep their entries. ``--dry-run`` writes nothing to the servos' EEPROM
or to the file, and skips the direction step (it moves the joints).
"""

from __future__ import annotations

import argparse
import select
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from robodress.errors import ConfigError, HardwareError
from robodress.hal.dynamixel.config import (
    CalibrationFile,
    JointCalibration,
    load_hw_config,
    read_calibration,
    read_hw_config_file,
    write_calibration,
    write_hw_config,
)
from robodress.model import MujocoKinematics, RigModel, load_rig
from robodress.tools import calibration as calib
from robodress.tools.common import (
    EXIT_OK,
    EXIT_PROBLEM,
    add_bus_arguments,
    ask,
    confirm,
    emit_json,
    open_bus,
    run_tool,
)

STEPS = ("homing", "range", "direction")


def motion_hint(rig: RigModel, kin: MujocoKinematics, q: np.ndarray, index: int, dq: float) -> str:
    """What a step ``dq`` [rad] of joint ``index`` looks like in the twin, in words."""
    joint = rig.joints[index]
    if joint.gripper_of:
        return "the gripper opens" if dq > 0 else "the gripper closes"
    for eff in rig.effectors.values():
        if index in eff.chain:
            site = eff.tip_site or eff.name
            q1 = q.copy()
            q1[index] += dq
            d = kin.site_pose(q1, site).p_world - kin.site_pose(q, site).p_world
            axis = int(np.argmax(np.abs(d)))
            sign = "+" if d[axis] > 0 else "-"
            return (
                f"{site} moves {100 * np.linalg.norm(d):.1f} cm, mostly toward "
                f"{sign}{'xyz'[axis]} (world)"
            )
    return f"{joint.name} turns by {dq:+.2f} rad"


def _enter_pressed(timeout: float) -> bool:
    ready, _, _ = select.select([sys.stdin], [], [], timeout)
    if ready:
        sys.stdin.readline()
        return True
    return False


def record_ranges(rec: calib.RangeRecorder, seconds: float | None, quiet: bool) -> None:
    """Sample until Enter (or for ``seconds`` [s])."""
    if seconds is None and not sys.stdin.isatty():
        raise ConfigError(
            None, "range-seconds", "no terminal to press Enter at: pass --range-seconds"
        )
    rec.start()
    end = None if seconds is None else time.monotonic() + seconds
    last_note = time.monotonic()
    while True:
        rec.sample()
        now = time.monotonic()
        if end is not None:
            if now >= end:
                break
            time.sleep(0.02)
        elif _enter_pressed(0.05):
            break
        if not quiet and now - last_note > 2.0:
            last_note = now
            short = rec.shortfalls()
            print(
                f"  {rec.samples} samples; still to reach: "
                + (
                    ", ".join(f"{k} {'min' if a > b else 'max'}" for k, (a, b) in short.items())
                    or "nothing"
                )
            )


def _entries(previous: CalibrationFile | None) -> dict[str, JointCalibration]:
    return dict(previous.joints) if previous is not None else {}


def calibrate(args: argparse.Namespace) -> dict[str, Any]:
    """Run the steps the arguments ask for; returns the report (see the module docstring)."""
    hw = Path(args.hw)
    file = read_hw_config_file(hw)
    cal_path = (hw.parent / file.calibration).resolve()
    previous = read_calibration(cal_path) if cal_path.is_file() else None
    rig = load_rig(args.rig)
    joints = calib.resolve_joints(file, rig, previous, hw)
    if args.joints:
        names = [n.strip() for n in args.joints.split(",") if n.strip()]
        unknown = [n for n in names if n not in {j.joint for j in joints}]
        if unknown:
            raise ConfigError(
                hw, "joints", f"not in the config: {unknown}", [j.joint for j in joints]
            )
        joints = [j for j in joints if j.joint in names]
    steps = STEPS if args.step == "all" else (args.step,)
    entries = _entries(previous)
    if "homing" not in steps:
        lacking = [j.joint for j in joints if j.joint not in entries]
        if lacking:
            raise ConfigError(
                cal_path,
                "joints",
                f"no calibration for {lacking} yet: run --step homing (or all) first",
            )
    quiet = args.json
    say = (lambda *_: None) if quiet else print
    report: dict[str, Any] = {
        "config": str(hw),
        "calibration": str(cal_path),
        "steps": list(steps),
        "dry_run": args.dry_run,
        "problems": [],
        "warnings": [],
    }
    bus = open_bus(args, file.port, file.baud)
    try:
        silent = [
            f"{j.dxl_id} ({j.joint})"
            for j in joints
            if (info := bus.ping(j.dxl_id)) is None or info.model_number != j.table.number
        ]
        if silent:
            raise HardwareError(
                f"servos {silent} do not answer with their configured model at "
                f"{file.baud} baud: run robodress-scan"
            )
        if "homing" in steps:
            _homing(args, bus, joints, rig, file.operating_mode, entries, report, say)
        if "range" in steps:
            _range(args, bus, joints, entries, report, say, quiet)
        if "direction" in steps and args.dry_run:
            report["warnings"].append("the direction check moves the joints: skipped in a dry run")
        elif "direction" in steps:
            _direction(args, bus, joints, rig, file.operating_mode, entries, report, say)
    finally:
        bus.close()
    missing = [e.joint for e in file.joints if e.joint not in entries]
    if missing:
        raise ConfigError(
            cal_path, "joints", f"no calibration for {missing}: include them in --joints"
        )
    cal = CalibrationFile(
        version=1,
        rig=previous.rig if previous else rig.path.parent.name,
        created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        joints={e.joint: entries[e.joint] for e in file.joints},
    )
    report["joints"] = {k: v.model_dump(mode="json") for k, v in cal.joints.items()}
    problem = validate(file, cal, rig)
    if problem:
        report["problems"].append(problem)
    report["written"] = not args.dry_run
    report["backup"] = None
    if not args.dry_run:
        existed = cal_path.is_file()
        write_calibration(cal_path, cal)
        report["backup"] = str(cal_path.with_name(cal_path.name + ".bak")) if existed else None
    return report


def validate(file, cal: CalibrationFile, rig: RigModel) -> str | None:  # noqa: ANN001
    """Load the config with ``cal`` as a session would; the error, or None."""
    with tempfile.TemporaryDirectory() as d:
        cal_tmp = write_calibration(Path(d) / "calibration.yaml", cal)
        cfg_tmp = write_hw_config(
            Path(d) / "hw.yaml", file.model_copy(update={"calibration": str(cal_tmp)})
        )
        try:
            load_hw_config(cfg_tmp, rig)
        except ConfigError as exc:
            text = (
                f"a session would refuse this calibration: {exc.field}: "
                + str(exc).split(": ", 2)[-1]
            )
            if "in position mode" in text:
                text += " (set operating_mode: extended_position in the hw_config)"
            return text
    return None


def _homing(args, bus, joints, rig, mode, entries, report, say) -> None:  # noqa: ANN001
    say(f"homing: torque goes off on {len(joints)} servos - support the arms.")
    if not confirm("switch torque off now?", args.yes):
        raise HardwareError("homing aborted: nothing written")
    calib.torque_off(bus, joints)
    say("pose the rig at the MJCF home keyframe:")
    for j in joints:
        say(f"  {j.joint:<18} {rig.home[j.index]:+.3f} rad")
    if not args.yes:
        ask("press Enter when the rig is posed ")
    apply = {
        j.joint: (
            args.offsets
            if args.offsets != "keep"
            else entries[j.joint].offset_applied
            if j.joint in entries
            else "host"
        )
        for j in joints
    }
    results = calib.home(bus, joints, rig.home, apply, mode, args.dry_run)
    for j, r in zip(joints, results):
        old = entries.get(j.joint)
        entries[j.joint] = JointCalibration(
            offset=r.offset,
            direction=j.direction,
            range=old.range if old is not None else (j.lower, j.upper),
            offset_applied=r.offset_applied,
        )
        if r.note:
            report["warnings"].append(f"{j.joint}: {r.note}")
        say(
            f"  {j.joint:<18} id {j.dxl_id:3d} encoder {r.raw:6d} -> offset {r.offset:+6d} "
            f"({r.offset_applied}), reads {r.q_read:+.3f} rad"
        )
    report["homing"] = [asdict(r) for r in results]


def _range(args, bus, joints, entries, report, say, quiet) -> None:  # noqa: ANN001
    rec = calib.RangeRecorder(bus, joints, entries)
    say(
        "range: move every joint by hand to both ends of its range"
        + ("" if args.range_seconds is not None else "; press Enter when done")
    )
    record_ranges(rec, args.range_seconds, quiet)
    ranges, short = rec.ranges(), rec.shortfalls()
    for j in joints:
        lo, hi = ranges[j.joint]
        if not np.isfinite(lo):
            raise HardwareError(f"servo {j.dxl_id} ({j.joint}) gave no position while recording")
        entries[j.joint] = entries[j.joint].model_copy(
            update={"range": (round(lo, 4), round(hi, 4))}
        )
        say(f"  {j.joint:<18} [{lo:+.3f}, {hi:+.3f}] rad (needs [{j.lower:+.3f}, {j.upper:+.3f}])")
    for name, (a, b) in short.items():
        report["warnings"].append(
            f"{name}: the recorded range stops {a:.3f} rad short of the "
            f"lower and {b:.3f} rad of the upper limit; move it further "
            "or tighten its limits in the hw_config"
        )
    for name in rec.crossing_encoder_zero():
        report["warnings"].append(
            f"{name}: its range spans the encoder's zero; after a power "
            "cycle on the far side it reads one turn off (re-mount the horn)"
        )
    report["range"] = {k: list(v) for k, v in ranges.items()} | {"samples": rec.samples}


def _direction(args, bus, joints, rig, mode, entries, report, say) -> None:  # noqa: ANN001
    say(
        f"direction: each joint steps {args.direction_step:g} rad under torque and back, "
        "one at a time. Keep clear of the rig."
    )
    if not confirm("start?", args.yes):
        raise HardwareError("direction check aborted")
    kin = MujocoKinematics(rig)
    out = []
    for j in joints:
        speed = min(args.direction_speed, float(rig.v_max[j.index]))
        r = calib.step_joint(
            bus,
            j,
            entries[j.joint],
            mode,
            0.5 * float(rig.a_max[j.index]),
            args.direction_step,
            speed,
        )
        hint = motion_hint(rig, kin, rig.home, j.index, r.step_rad)
        item = asdict(r) | {"follows": r.follows, "hint": hint, "confirmed": None, "flipped": False}
        if not r.follows:
            report["problems"].append(
                f"servo {j.dxl_id} ({j.joint}) did not follow: commanded {r.commanded_ticks} "
                f"ticks, moved {r.moved_ticks} (blocked, Drive Mode reversed, or no power?)"
            )
        elif not args.yes:
            answer = ask(f"  {j.joint}: did it move so that {hint}? [Y/n] ").lower()
            item["confirmed"] = answer not in ("n", "no")
            if not item["confirmed"]:
                entries[j.joint] = calib.flipped(
                    entries[j.joint], float(rig.home[j.index]), j.table
                )
                item["flipped"] = True
                report["warnings"].append(
                    f"{j.joint}: direction flipped to {entries[j.joint].direction}; set "
                    "'direction' in the hw_config to match if it names one"
                )
        say(
            f"  {j.joint:<18} {r.commanded_ticks:+d} ticks -> moved {r.moved_ticks:+d}"
            + ("" if r.follows else "  (did not follow)")
        )
        out.append(item)
    report["direction"] = out


def print_summary(report: dict[str, Any]) -> None:
    for w in report["warnings"]:
        print(f"warning: {w}")
    for p in report["problems"]:
        print(f"! {p}")
    if report["written"]:
        backup = f" (previous kept as {report['backup']})" if report["backup"] else ""
        print(f"wrote {report['calibration']}{backup}")
    else:
        print("dry run: nothing written")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robodress-calibrate",
        description="Calibrate a rig: homing at the MJCF home keyframe, ranges, directions.",
    )
    add_bus_arguments(parser)
    parser.add_argument("--step", choices=[*STEPS, "all"], default="all")
    parser.add_argument("--joints", help="comma-separated joints (default: all)")
    parser.add_argument(
        "--offsets",
        choices=["keep", "host", "servo"],
        default="keep",
        help="where offsets are applied (default: as before, else host)",
    )
    parser.add_argument(
        "--range-seconds", type=float, help="record ranges this long [s] instead of until Enter"
    )
    parser.add_argument("--direction-step", type=float, default=0.1, help="[rad]")
    parser.add_argument("--direction-speed", type=float, default=0.5, help="[rad/s]")
    parser.add_argument("--dry-run", action="store_true", help="write no EEPROM and no file")
    parser.add_argument("--yes", action="store_true", help="ask nothing (accept every step)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``robodress-calibrate``."""

    def body(args: argparse.Namespace) -> int:
        if not args.hw:
            raise ConfigError(None, "hw", "robodress-calibrate needs a hardware config (--hw)")
        report = calibrate(args)
        if args.json:
            emit_json(report)
        else:
            print_summary(report)
        return EXIT_OK if not report["problems"] else EXIT_PROBLEM

    return run_tool("robodress-calibrate", build_parser(), body, argv)


__all__ = ["calibrate", "main", "motion_hint", "validate"]


if __name__ == "__main__":
    raise SystemExit(main())
