"""``robodress-scan``: find the servos on a port across baud rates and compare with a config.

Each line speed gets one broadcast ping that waits only as long as ids up to
``--max-id`` need (about 3 ms per id), then every servo found is pinged and its
Present Position read on its own to catch garbled replies: two servos sharing an
id answer on top of each other, which garbles a reply wherever they differ (the
model in a ping, the position in a read). A broadcast reply that fails its CRC
names its id too. Such ids are reported as duplicates, never as extra or missing
servos. With ``--hw`` the result is compared with the config: servos missing,
extra, at the wrong baud or of the wrong model. A config that does not validate
yet (no calibration on a new rig) is fine here: only its port, baud and joints
are read.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from dynamixel_sdk import COMM_RX_CORRUPT

from robodress.errors import UnknownNameError
from robodress.hal.dynamixel.bus import DynamixelBus, PingInfo
from robodress.hal.dynamixel.config import HwConfigFile, read_hw_config_file
from robodress.hal.dynamixel.crc import crc16
from robodress.hal.dynamixel.registers import Register, control_table
from robodress.tools.common import (
    DEFAULT_BAUDS,
    EXIT_OK,
    EXIT_PROBLEM,
    add_bus_arguments,
    emit_json,
    flat_bauds,
    open_bus,
    run_tool,
)


@dataclass
class ScanReport:
    """What a scan found (ids, models, bauds) and how it compares with a config.

    Attributes:
        port: The port scanned.
        bauds: Line speeds tried [bit/s].
        servos: Every servo found, by baud then id.
        duplicates: Ids found at more than one baud or answering garbled.
        garbled: (id, baud) pairs whose reply was corrupt.
        missing: Config servos found nowhere (``id``, ``joint``, ``model``).
        extra: Servos found that the config does not list.
        wrong_baud: Config servos found only at another baud (``id``, ``joint``, ``found``,
            ``expected``).
        wrong_model: Config servos of another model (``id``, ``joint``, ``found``, ``expected``).
        seconds: Wall time of the scan [s].
    """

    port: str
    bauds: list[int]
    servos: list[PingInfo]
    duplicates: list[int] = field(default_factory=list)
    garbled: list[tuple[int, int]] = field(default_factory=list)
    missing: list[dict[str, Any]] = field(default_factory=list)
    extra: list[PingInfo] = field(default_factory=list)
    wrong_baud: list[dict[str, Any]] = field(default_factory=list)
    wrong_model: list[dict[str, Any]] = field(default_factory=list)
    compared: bool = False
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        """Servos found, no duplicates, and (with a config) everything where it should be."""
        problems = self.duplicates or self.missing or self.extra
        return bool(self.servos) and not problems and not self.wrong_baud and not self.wrong_model

    def to_json(self) -> dict[str, Any]:
        return {
            "port": self.port,
            "bauds": self.bauds,
            "servos": [_servo_json(s) for s in self.servos],
            "duplicates": self.duplicates,
            "garbled": [{"id": i, "baud": b} for i, b in self.garbled],
            "compared_with_config": self.compared,
            "missing": self.missing,
            "extra": [_servo_json(s) for s in self.extra],
            "wrong_baud": self.wrong_baud,
            "wrong_model": self.wrong_model,
            "ok": self.ok,
            "seconds": round(self.seconds, 3),
        }


def _servo_json(s: PingInfo) -> dict[str, Any]:
    return {
        "id": s.dxl_id,
        "model": s.model,
        "model_number": s.model_number,
        "firmware": s.firmware,
        "baud": s.baud,
    }


def ping_result(bus: DynamixelBus, dxl_id: int) -> int:
    """The SDK's result of one ping without retries (``COMM_RX_CORRUPT`` for a garbled reply)."""
    bus.port.is_using = False
    try:
        _, result, _ = bus.ph.ping(bus.port, dxl_id)
    finally:
        bus.port.is_using = False
    return int(result)


def read_result(bus: DynamixelBus, info: PingInfo) -> int:
    """The SDK's result of one Present Position read without retries (0 when not known)."""
    try:
        spec = control_table(info.model or str(info.model_number)).spec(Register.PRESENT_POSITION)
    except UnknownNameError:
        return 0
    bus.port.is_using = False
    try:
        _, result, _ = bus.ph.readTxRx(bus.port, info.dxl_id, spec.address, spec.size)
    finally:
        bus.port.is_using = False
    return int(result)


#: A ping's status packet: header (4), id, length (2), instruction, error, model (2),
#: firmware, CRC (2).
_PING_STATUS_LENGTH = 14


def garbled_ping_ids(raw: bytes) -> list[int]:
    """Ids of the ping status packets in ``raw`` whose CRC fails (two servos on one id)."""
    ids, k = [], raw.find(b"\xff\xff\xfd\x00")
    while k >= 0 and k + _PING_STATUS_LENGTH <= len(raw):
        packet = raw[k : k + _PING_STATUS_LENGTH]
        if crc16(packet[:-2]) != packet[-2] | packet[-1] << 8 and packet[4] not in ids:
            ids.append(packet[4])
        k = raw.find(b"\xff\xff\xfd\x00", k + 4)
    return ids


@contextmanager
def _recording(bus: DynamixelBus) -> Iterator[bytearray]:
    """Every byte the port reads while inside, in order."""
    seen = bytearray()
    read = bus.port.readPort

    def recorded(length: int) -> bytes:
        data = read(length)
        seen.extend(data)
        return data

    bus.port.readPort = recorded  # type: ignore[method-assign]
    try:
        yield seen
    finally:
        del bus.port.readPort  # back to the class's method


def scan_bus(
    bus: DynamixelBus, bauds: Sequence[int], max_id: int = 252, verify: int = 2
) -> tuple[list[PingInfo], list[tuple[int, int]]]:
    """Servos answering at each line speed, and the (id, baud) pairs that answered garbled.

    Args:
        bus: An open bus (left at its original speed).
        bauds: Line speeds to try [bit/s].
        max_id: Highest id the broadcast ping waits for.
        verify: Unicast pings and reads per servo found (0 skips the check for shared ids).
    """
    original = bus.baud
    found: list[PingInfo] = []
    garbled: list[tuple[int, int]] = []
    try:
        for baud in bauds:
            bus.set_line_speed(baud)
            with _recording(bus) as raw:
                answers = bus.broadcast_ping(max_id)
            shared = [i for i in garbled_ping_ids(bytes(raw)) if i not in answers]
            garbled += [(i, baud) for i in shared]
            for dxl_id in sorted(answers):
                found.append(answers[dxl_id])
                results = [ping_result(bus, dxl_id) for _ in range(verify)]
                results += [read_result(bus, answers[dxl_id]) for _ in range(verify)]
                if COMM_RX_CORRUPT in results:
                    garbled.append((dxl_id, baud))
    finally:
        bus.set_line_speed(original)
    return found, garbled


def compare_with_config(report: ScanReport, config: HwConfigFile) -> None:
    """Fill ``report``'s missing / extra / wrong_baud / wrong_model from ``config``."""
    report.compared = True
    by_id: dict[int, list[PingInfo]] = {}
    for s in report.servos:
        by_id.setdefault(s.dxl_id, []).append(s)
    wanted = {e.id: e for e in config.joints}
    shared = {i for i, _ in report.garbled}  # reported as duplicates, not missing or extra
    for e in config.joints:
        expected = control_table(e.model)
        hits = by_id.get(e.id, [])
        if not hits and e.id in shared:
            continue
        if not hits:
            report.missing.append({"id": e.id, "joint": e.joint, "model": expected.model})
            continue
        at_baud = [s for s in hits if s.baud == config.baud]
        if not at_baud:
            report.wrong_baud.append(
                {
                    "id": e.id,
                    "joint": e.joint,
                    "found": sorted(s.baud for s in hits),
                    "expected": config.baud,
                }
            )
        s = (at_baud or hits)[0]
        if s.model_number != expected.number:
            report.wrong_model.append(
                {
                    "id": e.id,
                    "joint": e.joint,
                    "found": s.model or s.model_number,
                    "expected": expected.model,
                }
            )
    report.extra = [s for s in report.servos if s.dxl_id not in wanted and s.dxl_id not in shared]


def _duplicates(servos: list[PingInfo], garbled: list[tuple[int, int]]) -> list[int]:
    seen: dict[int, int] = {}
    for s in servos:
        seen[s.dxl_id] = seen.get(s.dxl_id, 0) + 1
    return sorted({i for i, n in seen.items() if n > 1} | {i for i, _ in garbled})


def run_scan(args: argparse.Namespace) -> ScanReport:
    """Scan the port the arguments name; compare with ``--hw`` when given."""
    config = read_hw_config_file(args.hw) if args.hw else None
    bauds = flat_bauds(args.baud)
    if bauds is None:
        bauds = list(DEFAULT_BAUDS)
        if config is not None and config.baud not in bauds:
            bauds.append(config.baud)
    port = args.port or (config.port if config is not None else None)
    t0 = time.monotonic()
    bus = open_bus(args, port, bauds[0])
    try:
        servos, garbled = scan_bus(bus, bauds, args.max_id, verify=0 if args.no_verify else 2)
        report = ScanReport(bus.port.port_name, bauds, servos, garbled=garbled)
        if config is not None:
            missing_ids = [e.id for e in config.joints if e.id not in {s.dxl_id for s in servos}]
            bus.set_line_speed(config.baud)
            for dxl_id in missing_ids:  # a garbled answer hints at two servos on one id
                if any(ping_result(bus, dxl_id) == COMM_RX_CORRUPT for _ in range(3)):
                    report.garbled.append((dxl_id, config.baud))
    finally:
        bus.close()
    report.duplicates = _duplicates(report.servos, report.garbled)
    if config is not None:
        compare_with_config(report, config)
    report.seconds = time.monotonic() - t0
    return report


def print_report(report: ScanReport) -> None:
    print(
        f"port {report.port}, bauds {', '.join(str(b) for b in report.bauds)} "
        f"({report.seconds:.2f} s)"
    )
    if not report.servos:
        print("no servo answered: check power, wiring and the port")
    for s in report.servos:
        print(
            f"  id {s.dxl_id:3d}  {s.model or s.model_number!s:<12} firmware {s.firmware:3d}"
            f"  at {s.baud} baud"
        )
    notes = [
        (
            f"duplicate id {i}: two servos answer to it"
            if any(g[0] == i for g in report.garbled)
            else f"id {i} is used at several bauds"
        )
        for i in report.duplicates
    ]
    notes += [f"missing: id {m['id']} ({m['joint']}, {m['model']})" for m in report.missing]
    notes += [
        f"extra: id {s.dxl_id} ({s.model}) at {s.baud} baud is not in the config"
        for s in report.extra
    ]
    notes += [
        f"wrong baud: id {w['id']} ({w['joint']}) at {w['found']}, config says {w['expected']}"
        for w in report.wrong_baud
    ]
    notes += [
        f"wrong model: id {w['id']} ({w['joint']}) is a {w['found']}, config says {w['expected']}"
        for w in report.wrong_model
    ]
    for n in notes:
        print(f"  ! {n}")
    if report.compared and report.ok:
        print("every servo of the config answers at its baud with its model")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robodress-scan",
        description="Find Dynamixel servos on a port across baud rates.",
    )
    add_bus_arguments(
        parser,
        baud_help="line speeds to try [bit/s] (repeatable or a list; "
        f"default {', '.join(str(b) for b in DEFAULT_BAUDS)})",
    )
    parser.add_argument("--max-id", type=int, default=252, help="highest id to wait for")
    parser.add_argument(
        "--no-verify", action="store_true", help="skip the per-servo ping that catches shared ids"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``robodress-scan``."""

    def body(args: argparse.Namespace) -> int:
        report = run_scan(args)
        if args.json:
            emit_json(report.to_json())
        else:
            print_report(report)
        if report.compared:
            return EXIT_OK if report.ok else EXIT_PROBLEM
        return EXIT_OK if report.servos and not report.duplicates else EXIT_PROBLEM

    return run_tool("robodress-scan", build_parser(), body, argv)


__all__ = ["ScanReport", "compare_with_config", "main", "ping_result", "scan_bus"]


if __name__ == "__main__":
    raise SystemExit(main())
