"""``robodress-check``: is this rig ready for a session? Servos, calibration, port, cycle time.

Loads a hardware config and checks, without moving anything or writing EEPROM:

- every servo answers at the config's baud with the expected model, without a
  hardware error;
- the calibration file exists and matches the servos: offsets kept in the
  servos' Homing Offset register are there, and every joint reads inside its
  limits (a swapped servo or a re-mounted horn shows up here);
- the port's FTDI latency timer (1 ms recommended; a pty is "not an FTDI port");
- one control cycle (the backend's group state read plus the goal Sync Write),
  timed over ``--cycles`` repetitions, and the control rate it allows.

The only writes are to RAM items that move nothing: the indirect-address map of
the state read (the backend writes the same at connect) and the LED (rewritten
with its own value to time a Sync Write).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from robodress.errors import ConfigError
from robodress.hal.dynamixel.bus import BusError, DynamixelBus, detect_latency_ms
from robodress.hal.dynamixel.config import (
    HardwareConfig,
    HwConfigFile,
    ServoJoint,
    load_hw_config,
    read_hw_config_file,
)
from robodress.hal.dynamixel.registers import (
    FAST_SYNC_READ_MIN_FIRMWARE,
    OPERATING_MODES,
    RETURN_DELAY_UNIT_S,
    Register,
    control_table,
    decode_hardware_error,
)
from robodress.hal.dynamixel.state_block import plan_state_layout
from robodress.hal.dynamixel.units import pack
from robodress.model import load_rig
from robodress.tools.common import (
    EXIT_OK,
    EXIT_PROBLEM,
    add_bus_arguments,
    config_port,
    emit_json,
    flat_bauds,
    open_bus,
    run_tool,
)

#: How far outside its recorded range a joint may read [rad] (the backend's start tolerance).
RANGE_TOLERANCE = 0.05
#: Share of the control period the state read may take (the backend's read deadline).
READ_SHARE = 0.8


@dataclass
class ServoCheck:
    """One servo's answers (``q`` [rad] as the calibration reads it)."""

    id: int
    joint: str
    expected_model: str
    answered: bool = False
    model: str | None = None
    firmware: int | None = None
    hardware_error: list[str] = field(default_factory=list)
    operating_mode: int | None = None
    homing_offset: int | None = None
    q: float | None = None


@dataclass
class CheckReport:
    """Everything :func:`run_check` found; ``problems`` empty means ready."""

    config: str
    port: str
    baud: int
    calibration: dict[str, Any] = field(default_factory=dict)
    servos: list[ServoCheck] = field(default_factory=list)
    latency: dict[str, Any] = field(default_factory=dict)
    cycle: dict[str, Any] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["ok"] = self.ok
        return out


def latency_info(port: str) -> dict[str, Any]:
    """The port's FTDI latency timer [ms], or why there is none."""
    real = os.path.realpath(port)
    ms = detect_latency_ms(port)
    name = os.path.basename(real)
    sysfs = f"/sys/bus/usb-serial/devices/{name}/latency_timer"
    if ms is None:
        kind = "a pseudo-terminal" if real.startswith("/dev/pts/") else "no latency_timer in sysfs"
        return {"ftdi": False, "ms": None, "path": None, "note": f"not an FTDI port ({kind})"}
    note = "ok" if ms <= 1 else f"set it to 1 ms: echo 1 | sudo tee {sysfs}"
    return {"ftdi": True, "ms": ms, "path": sysfs, "note": note}


def check_servo(
    bus: DynamixelBus,
    j: ServoJoint | None,
    dxl_id: int,
    joint: str,
    model: str,
    config: HardwareConfig | None,
) -> ServoCheck:
    """Ping one servo and read what the check needs (nothing is written)."""
    table = control_table(model)
    out = ServoCheck(dxl_id, joint, table.model)
    info = bus.ping(dxl_id)
    if info is None:
        return out
    out.answered, out.firmware = True, info.firmware
    out.model = info.model or str(info.model_number)
    if info.model_number != table.number:
        return out
    out.hardware_error = list(
        decode_hardware_error(bus.read(dxl_id, table, Register.HARDWARE_ERROR_STATUS))
    )
    out.operating_mode = bus.read(dxl_id, table, Register.OPERATING_MODE)
    out.homing_offset = bus.read(dxl_id, table, Register.HOMING_OFFSET)
    if j is not None and config is not None:
        present = bus.read(dxl_id, table, Register.PRESENT_POSITION)
        raw = present - out.homing_offset
        out.q = joint_angle(config, j, raw + j.homing_offset)
    return out


def joint_angle(config: HardwareConfig, j: ServoJoint, ticks: int) -> float:
    """Joint angle [rad] of servo ``j`` at Present Position ``ticks`` under the calibration."""
    k = config.joints.index(j)
    t = np.array([jj.table.zero_ticks + jj.host_offset for jj in config.joints], dtype=np.int64)
    t[k] = ticks
    return float(config.tick_map().to_rad(t)[k])


def measure_cycle(
    bus: DynamixelBus, config: HardwareConfig, firmware: list[int], cycles: int
) -> dict[str, Any]:
    """Time the backend's cycle: the state group read and the goal Sync Write [ms]."""
    cfg = config.file
    tables = [j.table for j in config.joints]
    ids = config.ids
    layout = plan_state_layout(tables, cfg.state_read)
    if layout.mode == "indirect":  # RAM only; the backend writes the same map at connect
        first = layout.indirect[0][0]
        data = [b for _, target in layout.indirect for b in pack(target, 2)]
        for i in ids:
            bus.write_bytes(i, first, data)
    fast = cfg.fast_sync_read == "on" or (
        cfg.fast_sync_read == "auto" and min(firmware) >= FAST_SYNC_READ_MIN_FIRMWARE
    )
    delays = [bus.read(j.dxl_id, j.table, Register.RETURN_DELAY_TIME) for j in config.joints]
    bus.return_delay_s = max(delays) * RETURN_DELAY_UNIT_S
    reader = bus.group_reader(layout.address, layout.size, ids, fast)
    reads, failed = [], 0
    for _ in range(cycles):
        t0 = time.perf_counter()
        if bus.group_read(reader) != 0 or reader.missing:
            failed += 1
        reads.append(time.perf_counter() - t0)
    led = tables[0].spec(Register.LED)
    leds = {j.dxl_id: bus.read(j.dxl_id, j.table, Register.LED) for j in config.joints}
    writes = []
    for _ in range(max(5, cycles // 5)):
        t0 = time.perf_counter()
        bus.sync_write(led.address, led.size, leds)
        writes.append(time.perf_counter() - t0)
    goal_size = tables[0].spec(Register.GOAL_POSITION).size
    extra_wire = len(ids) * (goal_size - led.size) * 10.0 / bus.baud
    read_ms = 1e3 * np.array(reads)
    write_ms = 1e3 * (float(np.median(writes)) + extra_wire)
    cycle_ms = float(np.percentile(read_ms, 95)) + write_ms
    rate = cfg.control_rate_hz or load_rig().control_rate_hz
    return {
        "state_read": layout.mode,
        "fast_sync_read": fast,
        "bytes_per_servo": layout.size,
        "return_delay_us": max(delays) * RETURN_DELAY_UNIT_S * 1e6,
        "read_ms_median": round(float(np.median(read_ms)), 3),
        "read_ms_p95": round(float(np.percentile(read_ms, 95)), 3),
        "failed_reads": failed,
        "write_ms": round(write_ms, 3),
        "cycle_ms": round(cycle_ms, 3),
        "achievable_hz": round(1e3 * READ_SHARE / cycle_ms, 1),
        "control_rate_hz": rate,
        "ok": cycle_ms <= READ_SHARE * 1e3 / rate and failed == 0,
    }


def _load(
    args: argparse.Namespace, report_problems: list[str]
) -> tuple[HwConfigFile, HardwareConfig | None]:
    """(file, validated config or None): a missing calibration is a problem, not an error."""
    file = read_hw_config_file(args.hw)
    try:
        return file, load_hw_config(args.hw, load_rig(args.rig))
    except ConfigError as exc:
        if exc.field != "calibration":
            raise
        report_problems.append(f"{exc} (run robodress-calibrate)")
        return file, None


def run_check(args: argparse.Namespace) -> CheckReport:
    """Check the config ``--hw`` against the bus (see the module docstring)."""
    if not args.hw:
        raise ConfigError(None, "hw", "robodress-check needs a hardware config: pass --hw FILE")
    problems: list[str] = []
    file, config = _load(args, problems)
    port = config_port(file, args)
    bauds = flat_bauds(args.baud)
    baud = bauds[0] if bauds else file.baud
    report = CheckReport(str(args.hw), port, baud, problems=problems)
    if config is not None:
        cal = config.calibration
        report.calibration = {
            "path": str(config.calibration_path),
            "exists": True,
            "rig": cal.rig,
            "created": cal.created,
        }
    report.latency = latency_info(port)
    if report.latency["ftdi"] and report.latency["ms"] > 1:
        report.warnings.append(
            f"FTDI latency timer {report.latency['ms']:g} ms: {report.latency['note']}"
        )
    bus = open_bus(args, port, baud)
    try:
        joints = {j.dxl_id: j for j in config.joints} if config is not None else {}
        for e in file.joints:
            s = check_servo(bus, joints.get(e.id), e.id, e.joint, e.model, config)
            report.servos.append(s)
            _judge(s, joints.get(e.id), report)
        answered = [s for s in report.servos if s.answered and s.model == s.expected_model]
        mode = OPERATING_MODES[file.operating_mode]
        other_mode = [s.id for s in answered if s.operating_mode != mode]
        if other_mode:
            report.warnings.append(
                f"servos {other_mode} are in another operating mode; a session sets "
                f"{file.operating_mode} ({mode}) at connect"
            )
        if config is not None and len(answered) == len(report.servos):
            try:
                report.cycle = measure_cycle(
                    bus, config, [s.firmware or 0 for s in answered], args.cycles
                )
            except BusError as exc:
                report.problems.append(f"the cycle could not be timed: {exc}")
            c = report.cycle
            if c and not c["ok"]:
                report.problems.append(
                    f"a cycle takes {c['cycle_ms']:.2f} ms ({c['failed_reads']} failed reads): "
                    f"{c['achievable_hz']:.0f} Hz achievable, {c['control_rate_hz']:g} Hz "
                    "configured"
                )
    finally:
        bus.close()
    return report


def _judge(s: ServoCheck, j: ServoJoint | None, report: CheckReport) -> None:
    who = f"servo {s.id} ({s.joint})"
    if not s.answered:
        report.problems.append(f"{who} does not answer at {report.baud} baud")
        return
    if s.model != s.expected_model:
        report.problems.append(f"{who} is a {s.model}; the config says {s.expected_model}")
        return
    if s.hardware_error:
        report.problems.append(
            f"{who} has a hardware error: {', '.join(s.hardware_error)} (power-cycle or reboot it)"
        )
    if j is None:
        return
    if j.offset_applied == "servo" and s.homing_offset != j.homing_offset:
        report.warnings.append(
            f"{who}: Homing Offset {s.homing_offset}, the calibration says "
            f"{j.homing_offset} (written at connect; was the servo swapped?)"
        )
    lo, hi = j.q_min, j.q_max
    if s.q is not None and not lo - RANGE_TOLERANCE <= s.q <= hi + RANGE_TOLERANCE:
        report.problems.append(
            f"{who} reads {s.q:.3f} rad, outside its limits [{lo:.3f}, {hi:.3f}]: "
            "move it into range by hand, or recalibrate (swapped servo, re-mounted horn?)"
        )


def print_report(r: CheckReport) -> None:
    print(f"config {r.config}: port {r.port} at {r.baud} baud")
    if r.calibration:
        print(
            f"  calibration {r.calibration['path']} (rig {r.calibration['rig']}, "
            f"created {r.calibration['created']})"
        )
    for s in r.servos:
        state = "no answer" if not s.answered else f"{s.model} fw {s.firmware}"
        q = "" if s.q is None else f"  q {s.q:+.3f} rad"
        print(f"  id {s.id:3d} {s.joint:<18} {state:<22}{q}")
    lat = r.latency
    print(
        f"  latency timer: {lat['ms']:g} ms ({lat['note']})"
        if lat["ftdi"]
        else f"  latency timer: {lat['note']}"
    )
    if r.cycle:
        c = r.cycle
        print(
            f"  cycle: read {c['read_ms_median']:.2f} ms median / {c['read_ms_p95']:.2f} ms p95"
            f" ({c['state_read']}, {'fast ' if c['fast_sync_read'] else ''}sync read), write "
            f"{c['write_ms']:.2f} ms -> {c['achievable_hz']:.0f} Hz achievable "
            f"({c['control_rate_hz']:g} Hz configured)"
        )
    for w in r.warnings:
        print(f"  warning: {w}")
    for p in r.problems:
        print(f"  ! {p}")
    print("ready" if r.ok else f"NOT READY: {len(r.problems)} problem(s)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robodress-check",
        description="Check a hardware config against the bus: servos, calibration, port, cycle.",
    )
    add_bus_arguments(parser)
    parser.add_argument("--cycles", type=int, default=100, help="cycles to time")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``robodress-check``."""

    def body(args: argparse.Namespace) -> int:
        report = run_check(args)
        if args.json:
            emit_json(report.to_json())
        else:
            print_report(report)
        return EXIT_OK if report.ok else EXIT_PROBLEM

    return run_tool("robodress-check", build_parser(), body, argv)


__all__ = ["CheckReport", "ServoCheck", "latency_info", "main", "measure_cycle", "run_check"]


if __name__ == "__main__":
    raise SystemExit(main())
