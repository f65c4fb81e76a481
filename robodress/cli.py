"""The ``robodress`` command line.

Subcommands: ``info`` (describe a rig). Errors a user can cause print one line
naming the file and exit with code 2; nothing moves.
"""

from __future__ import annotations

import os

# MuJoCo picks its GL backend when first imported: default to headless EGL.
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

from robodress import __version__, options  # noqa: E402
from robodress.errors import RobodressError  # noqa: E402

EXIT_USAGE = 2

Command = Callable[[argparse.Namespace], int]


def _cmd_info(args: argparse.Namespace) -> int:
    from robodress.model import load_rig

    rig = load_rig(args.rig)
    print(f"rig: {rig.path}")
    print(f"control rate: {rig.control_rate_hz:g} Hz")
    print(f"joints ({rig.nq}):")
    header = (
        f"  {'name':<18} {'servo':<12} {'lower':>7} {'upper':>7} {'v_max':>6} {'a_max':>6}  role"
    )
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
    print(f"collision spheres: {len(rig.spheres.radii)}, pairs checked: {len(rig.spheres.pairs)}")
    return 0


def _cmd_sim(args: argparse.Namespace) -> int:
    from robodress.control.run import run_in_twin

    verdict = run_in_twin(
        args.task,
        seed=args.seed,
        n_vertices=args.vertices,
        runs_root=args.runs,
        video=args.video,
        viewer=args.viewer,
        studio=args.studio,
        realtime=args.realtime,
        quiet=args.json,
    )
    if args.json:
        print(json.dumps(verdict))
    return 0 if verdict["success"] else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    args.task = "sleeve"
    args.viewer = args.studio = args.realtime = False
    args.vertices = None
    return _cmd_sim(args)


def _cmd_replay(args: argparse.Namespace) -> int:
    from robodress.control.replay import replay_run

    out = replay_run(Path(args.run), video=args.video, viewer=args.viewer)
    print(f"replayed {args.run}" + (f" -> {out}" if out else ""))
    return 0


def _cmd_dots(args: argparse.Namespace) -> int:
    from robodress.tools.dots import task_layout, write_layout

    garment, layout, asked = task_layout(args.task)
    out = Path(args.out or f"dots-{Path(args.task).stem}")
    table, picture = write_layout(garment, layout, out)
    note = "" if asked else " (the task's camera has no markers: the default layout)"
    print(f"{layout.n_markers} dots{note}: {picture}, {table}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from robodress.control.hil import main_run

    return main_run(args)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--seed", type=options.seed, default=0, help="random seed of the planners (>= 0)"
    )
    p.add_argument(
        "--runs", type=options.folder, help="folder for run folders (default: ./runs; created)"
    )
    p.add_argument("--json", action="store_true", help="print the verdict as JSON (last line)")


def build_parser() -> argparse.ArgumentParser:
    parser = options.Parser(
        prog="robodress",
        description="Dressing control for Dynamixel servo arms, with a MuJoCo twin.",
    )
    parser.add_argument("--version", action="version", version=f"robodress {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    # -v after the subcommand too (a subcommand that does not see it leaves the count alone)
    verbose = argparse.ArgumentParser(add_help=False)
    verbose.add_argument(
        "-v", "--verbose", action="count", default=argparse.SUPPRESS, help="more log output"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def command(name: str, help_: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, parents=[verbose], help=help_)

    info = command("info", "describe a rig: joints, limits, effectors, spheres")
    info.add_argument("rig", nargs="?", help="rig MJCF (default: the reference rig)")
    info.set_defaults(func=_cmd_info)

    demo = command("demo", "dress a sleeve in the MuJoCo twin (headless) and report")
    _add_run_options(demo)
    demo.add_argument("--video", help="MP4 path (default: video.mp4 in the run folder)")
    demo.set_defaults(func=_cmd_demo)

    sim = command("sim", "run a task in the MuJoCo twin")
    sim.add_argument("task", help="a shipped task's name (sleeve, assist) or a task file")
    _add_run_options(sim)
    sim.add_argument("--vertices", type=int, help="garment resolution (vertex count)")
    watch = sim.add_mutually_exclusive_group()
    watch.add_argument("--viewer", action="store_true", help="MuJoCo's viewer (needs a display)")
    watch.add_argument("--studio", action="store_true", help="web viewer on localhost")
    watch.add_argument("--video", help="write an MP4 here")
    sim.add_argument("--realtime", action="store_true", help="pace the twin to the wall clock")
    sim.set_defaults(func=_cmd_sim)

    run = command("run", "a hardware-in-the-loop session on a Dynamixel rig")
    from robodress.control.hil_options import add_run_arguments

    add_run_arguments(run)
    run.set_defaults(func=_cmd_run)

    dots = command("dots", "where to put a task's garment dots (plot and table)")
    dots.add_argument("task", nargs="?", default="sleeve", help="a shipped task or a task file")
    dots.add_argument(
        "--out",
        type=options.folder,
        help="folder for dots.png and dots.csv, existing or new (default: ./dots-<task>)",
    )
    dots.set_defaults(func=_cmd_dots)

    replay = command("replay", "replay a run folder in the twin (viewer or video)")
    replay.add_argument("run", help="a run folder (with ticks.jsonl and summary.json)")
    replay.add_argument(
        "--video", help="write an MP4 here (default: the viewer if a display exists)"
    )
    replay.add_argument("--viewer", action="store_true", help="MuJoCo's viewer")
    replay.set_defaults(func=_cmd_replay)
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
