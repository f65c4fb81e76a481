"""``robodress-setup-servo``: give one servo its id and baud rate, with confirmation.

Connect the servo alone (a new servo answers as id 1 at 57600 baud, like every
other new one). The tool finds it across the baud rates (or at ``--baud`` /
``--id``), shows what it will change and asks before writing (``--yes`` skips
the question, ``--dry-run`` writes nothing). ID and Baud Rate are EEPROM items:
torque goes off first. The servo is pinged at its new id and baud at the end.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from robodress.errors import ConfigError, HardwareError
from robodress.hal.dynamixel.bus import DynamixelBus, PingInfo
from robodress.hal.dynamixel.registers import BAUD_RATES, control_table_for_number
from robodress.tools.common import (
    DEFAULT_BAUDS,
    EXIT_OK,
    EXIT_PROBLEM,
    add_bus_arguments,
    confirm,
    emit_json,
    flat_bauds,
    open_bus,
    run_tool,
)
from robodress.tools.scan import scan_bus


def find_servo(bus: DynamixelBus, bauds: list[int], dxl_id: int | None, max_id: int) -> PingInfo:
    """The one servo to set up: the only one on the bus, or the one answering at ``dxl_id``.

    Raises:
        HardwareError: None found, or several when no id was given (connect it alone).
    """
    if dxl_id is not None and len(bauds) == 1:
        bus.set_line_speed(bauds[0])
        info = bus.ping(dxl_id)
        if info is None:
            raise HardwareError(f"no servo answers at id {dxl_id}, {bauds[0]} baud")
        return info
    found, garbled = scan_bus(bus, bauds, max_id, verify=1)
    if garbled:
        raise HardwareError(
            f"garbled replies from ids {sorted({i for i, _ in garbled})}: "
            "two servos share an id; connect the servo alone"
        )
    if dxl_id is not None:
        found = [f for f in found if f.dxl_id == dxl_id]
    if not found:
        where = f"id {dxl_id}" if dxl_id is not None else "any id"
        raise HardwareError(f"no servo answers at {where} at {bauds} baud: check power and wiring")
    if len(found) > 1:
        listed = ", ".join(f"id {f.dxl_id} at {f.baud}" for f in found)
        raise HardwareError(
            f"{len(found)} servos answer ({listed}): connect the one to set up "
            "alone, or name it with --id and one --baud"
        )
    return found[0]


def apply_setup(
    bus: DynamixelBus, servo: PingInfo, new_id: int | None, new_baud: int | None
) -> PingInfo:
    """Write the new id, then the new baud (torque off first); returns the servo's new ping.

    Raises:
        HardwareError: The new id is taken, a write failed, or the servo is silent afterwards.
    """
    table = control_table_for_number(servo.model_number)
    bus.set_line_speed(servo.baud)
    dxl_id = servo.dxl_id
    if new_id is not None and new_id != dxl_id:
        bus.set_id(dxl_id, new_id, table)
        dxl_id = new_id
    baud = servo.baud
    if new_baud is not None and new_baud != baud:
        bus.set_servo_baud(dxl_id, new_baud, table)
        baud = new_baud
        bus.set_line_speed(baud)
    after = bus.ping(dxl_id)
    if after is None or after.model_number != servo.model_number:
        raise HardwareError(f"the servo does not answer at id {dxl_id}, {baud} baud after setup")
    return after


def _json(info: PingInfo) -> dict[str, Any]:
    return {"id": info.dxl_id, "model": info.model, "firmware": info.firmware, "baud": info.baud}


def run_setup(args: argparse.Namespace) -> int:
    if not args.port:
        raise ConfigError(None, "port", "pass --port (the servo's adapter)")
    if args.new_id is not None and not 0 <= args.new_id <= 252:
        raise ConfigError(None, "new-id", f"an id is 0..252, got {args.new_id}")
    if args.new_baud is not None and args.new_baud not in BAUD_RATES.values():
        raise ConfigError(
            None,
            "new-baud",
            f"a servo cannot run at {args.new_baud} baud",
            [str(b) for b in BAUD_RATES.values()],
        )
    bauds = flat_bauds(args.baud) or list(DEFAULT_BAUDS)
    bus = open_bus(args, args.port, bauds[0])
    try:
        servo = find_servo(bus, bauds, args.id, args.max_id)
        target_id = servo.dxl_id if args.new_id is None else args.new_id
        target_baud = servo.baud if args.new_baud is None else args.new_baud
        plan = (
            f"servo id {servo.dxl_id} ({servo.model}, firmware {servo.firmware}) at "
            f"{servo.baud} baud -> id {target_id} at {target_baud} baud"
        )
        changes = (target_id, target_baud) != (servo.dxl_id, servo.baud)
        out: dict[str, Any] = {
            "found": _json(servo),
            "target": {"id": target_id, "baud": target_baud},
            "written": False,
            "dry_run": args.dry_run,
        }
        if not args.json:
            print(
                plan
                if changes
                else f"servo id {servo.dxl_id} ({servo.model}) at "
                f"{servo.baud} baud: nothing to change"
            )
        if not changes or args.dry_run:
            if args.dry_run and changes and not args.json:
                print("dry run: nothing written")
            if args.json:
                emit_json(out)
            return EXIT_OK
        if not confirm("write the new id/baud to the servo's EEPROM?", args.yes):
            print("aborted: nothing written")
            return EXIT_PROBLEM
        after = apply_setup(bus, servo, args.new_id, args.new_baud)
        out.update(written=True, after=_json(after))
        if args.json:
            emit_json(out)
        else:
            print(f"done: id {after.dxl_id} answers at {after.baud} baud")
        return EXIT_OK
    finally:
        bus.close()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robodress-setup-servo",
        description="Set the id and baud rate of one Dynamixel servo connected alone.",
    )
    add_bus_arguments(
        parser,
        hw=False,
        baud_help="the servo's present baud rate(s) to try (default: the common ones)",
    )
    parser.add_argument("--id", type=int, help="the servo's present id (default: find it)")
    parser.add_argument("--new-id", type=int, help="id to give it (0-252)")
    parser.add_argument("--new-baud", type=int, help="baud rate to give it [bit/s]")
    parser.add_argument("--max-id", type=int, default=252, help="highest id to look for")
    parser.add_argument("--dry-run", action="store_true", help="show the change, write nothing")
    parser.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``robodress-setup-servo``."""
    return run_tool("robodress-setup-servo", build_parser(), run_setup, argv)


__all__ = ["apply_setup", "find_servo", "main"]


if __name__ == "__main__":
    raise SystemExit(main())
