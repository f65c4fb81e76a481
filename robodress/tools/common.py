"""What the tools share: their arguments, opening the bus, prompts and the exit codes."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from robodress import options
from robodress.errors import ConfigError, RobodressError
from robodress.hal.dynamixel.bus import SUPPORTED_BAUDS, DynamixelBus
from robodress.hal.dynamixel.config import HardwareConfig, HwConfigFile, load_hw_config
from robodress.model import RigModel, load_rig

#: Line speeds a scan tries when none is given [bit/s] (the servos' common settings).
DEFAULT_BAUDS = (57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000)

EXIT_OK = 0
EXIT_PROBLEM = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def parse_bauds(text: str) -> list[int]:
    """Baud rates from ``"57600,1000000"`` (or one number) [bit/s]."""
    out = []
    for part in text.replace(" ", ",").split(","):
        if not part:
            continue
        try:
            baud = int(float(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a baud rate: {part!r}") from None
        if baud not in SUPPORTED_BAUDS:
            raise argparse.ArgumentTypeError(
                f"{baud} is not a supported baud rate (valid: {SUPPORTED_BAUDS})"
            )
        out.append(baud)
    if not out:
        raise argparse.ArgumentTypeError("no baud rate given")
    return out


def flat_bauds(values: list[list[int]] | None) -> list[int] | None:
    """``--baud`` given several times and/or as lists, flattened without repeats."""
    if not values:
        return None
    out: list[int] = []
    for group in values:
        out += [b for b in group if b not in out]
    return out


def add_bus_arguments(
    parser: argparse.ArgumentParser, hw: bool = True, baud_help: str | None = None
) -> None:
    """``--port``, ``--baud``, ``--hw``, ``--rig`` and the timeout options."""
    parser.add_argument("--port", help="serial port (overrides the hw_config's port)")
    parser.add_argument(
        "--baud",
        type=parse_bauds,
        action="append",
        help=baud_help or "line speed [bit/s]; repeat it or give a list (57600,1000000)",
    )
    if hw:
        parser.add_argument("--hw", help="hardware config, e.g. hw_config/reference_rig.yaml")
        parser.add_argument("--rig", help="rig MJCF (default: the reference rig)")
    parser.add_argument(
        "--latency-ms",
        type=options.non_negative,
        help="the adapter's latency [ms] (default: the FTDI latency timer, else 1)",
    )
    parser.add_argument(
        "--slack-ms",
        type=options.non_negative,
        default=1.0,
        help="added to every packet timeout [ms]",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")


def open_bus(args: argparse.Namespace, port: str | None, baud: int) -> DynamixelBus:
    """An open bus on ``port`` (``--port`` wins) at ``baud`` with the tool's timeouts."""
    port = args.port or port
    if not port:
        raise ConfigError(None, "port", "no port: pass --port or --hw")
    return DynamixelBus(port, baud, latency_ms=args.latency_ms, slack_ms=args.slack_ms).open()


def load_tool_config(args: argparse.Namespace) -> tuple[RigModel, HardwareConfig]:
    """The rig and the validated hardware config named by ``--hw`` (and ``--rig``)."""
    if not args.hw:
        raise ConfigError(None, "hw", "this tool needs a hardware config: pass --hw FILE")
    rig = load_rig(args.rig)
    return rig, load_hw_config(args.hw, rig)


def config_port(config: HwConfigFile | HardwareConfig, args: argparse.Namespace) -> str:
    """The port to use: ``--port``, else the config's."""
    file = config.file if isinstance(config, HardwareConfig) else config
    return args.port or file.port


def ask(question: str) -> str:
    """One answer typed at the terminal ("" when there is no terminal)."""
    try:
        return input(question).strip()
    except EOFError:
        return ""


def confirm(question: str, yes: bool) -> bool:
    """True when ``yes`` (``--yes``) or the person answers y."""
    if yes:
        return True
    return ask(f"{question} [y/N] ").lower() in ("y", "yes")


def emit_json(data: dict[str, Any]) -> None:
    """Print one JSON object on one line (the last line of stdout)."""
    print(json.dumps(data, default=_json_default))


def _json_default(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def run_tool(
    name: str,
    parser: argparse.ArgumentParser,
    body: Callable[[argparse.Namespace], int],
    argv: Sequence[str] | None,
) -> int:
    """Parse ``argv``, set up logging and run ``body``; errors a user can cause exit 2."""
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(getattr(args, "verbose", 0), 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return body(args)
    except ConfigError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except RobodressError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_PROBLEM
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
