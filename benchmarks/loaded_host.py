"""The Dynamixel backend on a loaded host: how the Realtime Tick reference holds up.

A reply whose Realtime Tick lags the host clock by half a period is a late answer to
an earlier read and is dropped. The reference each reply is judged against used to
be the last reply taken; on a loaded host one reply handled late (the emulator, or
the host, kept from running for 10 ms or more) then made every prompt reply after it
look stale, and three failed cycles stopped the rig. The reference is now a minimum
filter of the clock offset (:mod:`robodress.hal.dynamixel.tick_reference`).

This runs the reference rig's 13 servos at 50 Hz on the emulated bus (in its own
process) while ``--burners`` processes spin on the CPU, holding the start pose for
``--cycles`` cycles per connect, with each reference in turn (runs interleaved, so
both see the same machine phases). Figures per reference: connects that ran to the
end, the cycle of each safe stop, failed cycles (state read failed, goal held) per
1000 cycles, and the cycles whose first reply was judged stale (of the last 200
reads that failed at their first attempt).

    python benchmarks/loaded_host.py --json                 # 2 burners, 6 runs each
    python benchmarks/loaded_host.py --burners 0 --runs 2
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing as mp
import statistics
import time

import numpy as np
from emulated_runs import connected_run, hold_pose

from robodress.hal.dynamixel.tick_reference import TickReference
from robodress.model import load_rig


class LastReplyReference(TickReference):
    """The earlier rule, for comparison: the last reply taken is the reference."""

    def take(self, where, ticks, t_read, t_received, above=None) -> None:  # noqa: ANN001
        self.tick[where] = ticks
        self.at_ms[where] = self.taken_ms[where] = 1000.0 * t_read
        self._oldest_ms = float(self.taken_ms.min())


def _burn(stop) -> None:  # noqa: ANN001
    while not stop.is_set():
        sum(range(10_000))


def one_run(rig, reference: str, cycles: int, slack_ms: float) -> dict:  # noqa: ANN001
    """Connect, hold the pose for ``cycles`` cycles; what happened."""

    def body(be, emu, out: dict) -> None:  # noqa: ANN001, ARG001
        reader = be._reader  # noqa: SLF001 - the tick reference is what this measures
        if reference == "last":
            old = reader._ticks  # noqa: SLF001
            reader._ticks = LastReplyReference(len(be.ids), old.stale_ms)  # noqa: SLF001
        out["failed_cycles"] = hold_pose(be, be.read_state().q, cycles, out)
        # The trace keeps the last 200 reads that failed at their first attempt.
        firsts = [entry["steps"][0] for entry in reader.trace if entry["steps"]]
        out["stale_first_replies"] = sum("stale" in s[4] for s in firsts)
        if out["stopped_at"] is not None:  # what the failed cycles before the stop did
            out["last_failed_reads"] = [
                [f"{1e3 * (s[0] - e['started']):.1f}-{1e3 * (s[1] - e['started']):.1f} ms "
                 f"{s[2]}: {s[4]}" for s in e["steps"]] for e in list(reader.trace)[-3:]]

    return connected_run(rig, slack_ms, body, reference=reference, cycles=0)


def machine_speed_s() -> float:
    """Seconds for a fixed loop (0.16 s on a quiet machine of this kind)."""
    t = time.perf_counter()
    sum(range(10**7))
    return time.perf_counter() - t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--burners", type=int, default=2, help="processes spinning on the CPU")
    ap.add_argument("--runs", type=int, default=6, help="connects per reference")
    ap.add_argument("--cycles", type=int, default=1000, help="cycles per connect (50 Hz)")
    ap.add_argument("--slack-ms", type=float, default=15.0, help="the bus's timeout slack")
    ap.add_argument("--reference", nargs="+", choices=["min", "last"], default=["min", "last"])
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    args = ap.parse_args(argv)
    logging.disable(logging.ERROR)
    rig = load_rig()
    speed = machine_speed_s()
    stop = mp.Event()
    burners = [mp.Process(target=_burn, args=(stop,), daemon=True) for _ in range(args.burners)]
    for b in burners:
        b.start()
    runs: dict[str, list[dict]] = {r: [] for r in args.reference}
    print(f"machine loop {speed:.2f} s; {args.burners} burners; {args.cycles} cycles per run")
    print(f"{'reference':>9} {'run':>4} {'failed cycles':>13} {'stale':>5}  outcome")
    try:
        for i in range(args.runs):
            for ref in args.reference:
                r = one_run(rig, ref, args.cycles, args.slack_ms)
                runs[ref].append(r)
                outcome = (f"ran {args.cycles} cycles" if r["stopped_at"] is None
                           else f"safe stop at cycle {r['stopped_at']}: {r['reason'][:60]}")
                print(f"{ref:>9} {i + 1:4d} {r.get('failed_cycles', 0):13d} "
                      f"{r.get('stale_first_replies', 0):5d}  {outcome}", flush=True)
                for steps in r.get("last_failed_reads", []):
                    print("        failed read: " + "; ".join(steps))
    finally:
        stop.set()
        for b in burners:
            b.join(timeout=2.0)
    summary: dict = {"burners": args.burners, "cycles": args.cycles, "machine_loop_s": speed,
                     "machine_loop_s_after": machine_speed_s(), "references": {}}
    for ref, rs in runs.items():
        per_k = [1000.0 * r.get("failed_cycles", 0) / max(r["cycles"], 1) for r in rs]
        summary["references"][ref] = {
            "runs": len(rs),
            "completed": sum(r["stopped_at"] is None for r in rs),
            "stopped_at": [r["stopped_at"] for r in rs if r["stopped_at"] is not None],
            "failed_cycles_per_1000_median": statistics.median(per_k) if per_k else float("nan"),
            "stale_first_replies_median": float(np.median(
                [r.get("stale_first_replies", 0) for r in rs])) if rs else float("nan"),
        }
    for ref, s in summary["references"].items():
        print(f"{ref}: {s['completed']}/{s['runs']} ran to the end; stops at {s['stopped_at']}; "
              f"failed cycles per 1000 {s['failed_cycles_per_1000_median']:.1f} (median)")
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
