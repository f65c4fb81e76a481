"""The command-line options of ``robodress run`` (a HIL session).

Kept apart from :mod:`robodress.control.hil`, which loads the bus, the twin and the
controller, so that building the CLI's parser stays cheap for every other command.
"""

from __future__ import annotations

from typing import Any

from robodress import options


def add_run_arguments(parser: Any) -> None:
    """The options of ``robodress run`` (for the CLI's subparser)."""
    parser.add_argument("--hw", required=True, help="hardware config (hw_config/*.yaml)")
    parser.add_argument("--task", required=True, help="a shipped task's name or a task file")
    parser.add_argument(
        "--speed-scale",
        type=options.fraction,
        help="fraction of the speed limits, in (0, 1] (default: 0.5 on a rig's first session, "
        "else 1)",
    )
    parser.add_argument("--yes", action="store_true", help="start without asking")
    parser.add_argument(
        "--max-seconds", type=options.positive, help="end the session after this long [s] (> 0)"
    )
    parser.add_argument("--port", help="serial port (overrides the config's)")
    parser.add_argument(
        "--runs", type=options.folder, help="folder for run folders (default: ./runs; created)"
    )
    parser.add_argument("--latency-ms", type=options.non_negative, help="adapter latency [ms]")
    parser.add_argument(
        "--slack-ms", type=options.non_negative, default=1.0, help="packet timeout slack [ms]"
    )
    parser.add_argument(
        "--seed", type=options.seed, default=0, help="random seed of the planners (>= 0)"
    )
