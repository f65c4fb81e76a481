"""The ``robodress`` command line.

Subcommands: ``info`` (describe a rig). Errors a user can cause print one line
naming the file and exit with code 2; nothing moves.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from robodress import __version__
from robodress.errors import RobodressError

EXIT_USAGE = 2

Command = Callable[[argparse.Namespace], int]


def _cmd_info(args: argparse.Namespace) -> int:
    from robodress.model import load_rig

    rig = load_rig(args.rig)
    print(f"rig: {rig.path}")
    print(f"control rate: {rig.control_rate_hz:g} Hz")
    print(f"joints ({rig.nq}):")
    header = f"  {'name':<18} {'servo':<12} {'lower':>7} {'upper':>7} {'v_max':>6} {'a_max':>6}  role"
    print(header)
    print(f"  {'':<18} {'':<12} {'[rad]':>7} {'[rad]':>7} {'rad/s':>6} {'rad/s2':>6}")
    for j in rig.joints:
        role = f"gripper of {j.gripper_of}" if j.gripper_of else "arm"
        print(
            f"  {j.name:<18} {j.servo or '-':<12} {j.lower:7.3f} {j.upper:7.3f} "
            f"{j.v_max:6.2f} {j.a_max:6.1f}  {role}"
        )
    print(f"end effectors ({len(rig.effectors)}):")
    for e in rig.effectors.values():
        chain = ", ".join(rig.joints[i].name for i in e.chain)
        tip = e.tip_site or "site z axis"
        print(f"  {e.name:<10} body {e.body}, parent joint {e.parent_joint}, tip {tip}")
        print(f"  {'':<10} chain: {chain}")
    n_caps = sum(len(c) for c in rig.capsules.values())
    print(f"limb capsules: {n_caps} on {len(rig.capsules)} bodies")
    print(
        f"collision spheres: {len(rig.spheres.radii)}, "
        f"pairs checked: {len(rig.spheres.pairs)}"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robodress",
        description="Dressing control for Dynamixel servo arms, with a MuJoCo twin.",
    )
    parser.add_argument("--version", action="version", version=f"robodress {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    info = sub.add_parser("info", help="describe a rig: joints, limits, effectors, spheres")
    info.add_argument("rig", nargs="?", help="rig MJCF (default: the reference rig)")
    info.set_defaults(func=_cmd_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``robodress`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    func: Command = args.func
    try:
        return func(args)
    except RobodressError as exc:
        print(f"robodress: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("robodress: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
