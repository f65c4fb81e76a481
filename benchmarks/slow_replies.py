"""The Dynamixel backend when the bus's replies become slower than the learnt timeout cap.

The state read caps its packet timeouts from the reply times it measures, so that a
lost reply costs little. This checks that a bus which then slows down (a loaded host, a
slower adapter) is still heard: the reference rig's 13 servos run at 50 Hz on the
emulated bus (in its own process), first 50 cycles as they are (the cap is learnt),
then ``--cycles`` more with every reply delayed by each ``--delay-ms`` in turn. Each
run is one connect; a safe stop ends it and is counted at the cycle it came.

Figures per delay: runs that reached the end, the cycle of each stop, the learnt cap
and the cap at the end [ms], and the back-offs (the cap raised after a cycle whose
reads ran it out).

    python benchmarks/slow_replies.py --json                 # 4, 12, 16 ms, 3 runs each
    python benchmarks/slow_replies.py --delay-ms 12 --runs 5
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics

import numpy as np
from emulated_runs import connected_run, hold_pose

from robodress.model import load_rig

LEARN_CYCLES = 50


def one_run(rig, delay_ms: float, cycles: int, slack_ms: float) -> dict:  # noqa: ANN001
    """Connect, learn the cap, slow the replies, run; what happened."""

    def body(be, emu, out: dict) -> None:  # noqa: ANN001
        q = be.read_state().q
        hold_pose(be, q, LEARN_CYCLES, out)
        reader = be._reader  # noqa: SLF001 - the cap is what this measures
        out["learnt_cap_ms"] = reader.timeout_cap_ms()
        out["reply_p50_ms"] = float(np.median(be._latencies_ms))  # noqa: SLF001
        emu.set_reply_delay(1e-3 * delay_ms)
        hold_pose(be, q, cycles, out)
        out["final_cap_ms"] = reader.timeout_cap_ms()
        out["backoffs"] = reader.backoffs

    return connected_run(rig, slack_ms, body, delay_ms=delay_ms)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delay-ms", type=float, nargs="+", default=[4.0, 12.0, 16.0])
    ap.add_argument("--runs", type=int, default=3, help="connects per delay")
    ap.add_argument("--cycles", type=int, default=100, help="cycles with the delay")
    ap.add_argument("--slack-ms", type=float, default=20.0, help="the bus's timeout slack")
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    rig = load_rig()
    summary: dict = {"cycles": args.cycles, "slack_ms": args.slack_ms, "delays": []}
    print(f"{'delay':>6} {'run':>4} {'learnt cap':>10} {'final cap':>9} {'backoffs':>8}  outcome")
    for delay in args.delay_ms:
        runs = [one_run(rig, delay, args.cycles, args.slack_ms) for _ in range(args.runs)]
        for i, r in enumerate(runs):
            outcome = (
                f"ran {args.cycles} cycles"
                if r["stopped_at"] is None
                else f"safe stop at cycle {r['stopped_at']}: {r['reason'][:70]}"
            )
            print(
                f"{delay:6.1f} {i + 1:4d} {r.get('learnt_cap_ms', float('nan')):10.1f} "
                f"{r.get('final_cap_ms', float('nan')):9.1f} {r.get('backoffs', 0):8d}  {outcome}"
            )
        summary["delays"].append(
            {
                "delay_ms": delay,
                "runs": len(runs),
                "completed": sum(r["stopped_at"] is None for r in runs),
                "stopped_at": [r["stopped_at"] for r in runs if r["stopped_at"] is not None],
                "learnt_cap_ms_median": statistics.median(
                    r.get("learnt_cap_ms", float("nan")) for r in runs
                ),
                "backoffs": [r.get("backoffs", 0) for r in runs],
            }
        )
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
