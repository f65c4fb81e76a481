"""The Dynamixel backend under bus faults: 50 Hz control with dropped, corrupted and silent replies.

The reference rig's 13 servos run on the emulated bus in a separate process with
5 % of replies dropped and 1 % corrupted (per reply). The controller loop sweeps
every joint (with targets now and then far outside the limits and far from the
last command, so the safety filter has work to do). While the rig is running, random
hardware errors (overload, overheating, input voltage, electrical shock) hit
random servos and random servos fall silent for 0.25 s, at moments scheduled
inside the emulator (about one event every 2.2 s of running).

Each safe stop is counted; the loop then recovers the way a user would: an explicit
``reboot()`` after a hardware error, a reconnect after a communication stop, and
goes on until the cycle count is reached.

Figures:
- ``bad_goals``: Goal Position writes that reached the emulated servos outside the
  limits, or more than one speed-window step (v_max * dt, +1 tick of rounding) from
  the previous goal written in the same session (a session ends at a stop or a
  reconnect; the hold written at a stop and the goal = present written at connect
  start a new one).
- ``hw_errors_stopped_in_one_period``: hardware errors whose stop was sent in the
  first control cycle after the fault (the detecting tick came at most one period
  after the fault and the stop left within that cycle); ``hw_error_stop_ms_max`` is
  the worst time from the fault to the stop (at most one period plus one bus read
  when the first read after the fault gets the servo's reply; when that read fails,
  that cycle's write is blocked and the stop follows one cycle later).
- ``silent_servo_detect_ms``: worst time from the emulator silencing a servo to the
  backend reporting that id as unresponsive (the safe stop follows separately).

Every cycle whose first state read failed is traced (its transactions, their
times and outcomes); the traces of the late stops are printed, and ``--trace N``
prints those of the first N cycles whose read failed altogether.

Usage: python benchmarks/bus_faults.py [--quick] [--json] [--cycles N] [--seed S] [--trace N]
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from collections import deque

import numpy as np

from robodress.errors import HardwareError
from robodress.hal.dynamixel.emulator import EmulatorOptions
from robodress.hal.dynamixel.emulator.rig import emulated_backend
from robodress.hal.dynamixel.safety_layer import ServoFaultError
from robodress.model import load_rig

HW_KINDS = ("overload", "overheating", "input_voltage", "electrical_shock")


class Injector(threading.Thread):
    """Schedules hardware errors and silences at random moments while the rig runs.

    The faults are scheduled inside the emulator ahead of time, so no traffic between
    this process and the emulator coincides with them; their times are read back from
    the emulator at the end.
    """

    def __init__(self, emu, ids, rng, mean_gap_s: float) -> None:  # noqa: ANN001
        super().__init__(daemon=True)
        self.emu, self.ids, self.rng, self.mean_gap = emu, ids, rng, mean_gap_s
        self.ready = threading.Event()
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.is_set():
            if not self.ready.wait(0.1):
                continue
            at = time.monotonic() + 0.2 + self.rng.exponential(self.mean_gap)
            dxl_id = int(self.rng.choice(self.ids))
            if self.rng.random() < 0.75:
                self.emu.schedule(at, "hardware_error", dxl_id, str(self.rng.choice(HW_KINDS)))
            else:
                self.emu.schedule(at, "silence", dxl_id, True)
                self.emu.schedule(at + 0.25, "silence", dxl_id, False)
            if self.done.wait(max(0.0, at - time.monotonic())):
                return
            self.ready.clear()
            self.done.wait(0.3)

    def events(self) -> list[tuple[str, int, float]]:
        """(kind, id, time) of every fault that fired: kind ``hw`` or ``silent``."""
        out = []
        for name, args, t in self.emu.fired():
            if name == "hardware_error":
                out.append(("hw", int(args[0]), t))
            elif name == "silence" and args[1]:
                out.append(("silent", int(args[0]), t))
        return out


def target(rig, limits, t: float, rng) -> np.ndarray:  # noqa: ANN001
    """A sweep of every joint; every ~2 s a jump far outside the limits."""
    mid = 0.5 * (limits.q_min + limits.q_max)
    half = 0.5 * (limits.q_max - limits.q_min)
    phase = np.arange(rig.nq) * 0.7
    q = mid + 0.8 * half * np.sin(2 * np.pi * 0.2 * t + phase)
    if rng.random() < 0.01:
        q = mid + 3.0 * half * rng.uniform(-1, 1, rig.nq)
    return q


def connect(be, stops: list[dict]) -> int:  # noqa: ANN001
    """Connect, retrying while faults make it fail; returns the failed attempts.

    A hardware error that strikes while connecting makes the connect refuse to switch
    on; it is recorded as a stop (at the refusal) and cleared the user's way, with a
    reboot of that servo, before the next attempt.
    """
    for attempt in range(100):
        try:
            be.connect()
            return attempt
        except ServoFaultError as exc:
            t = time.monotonic()  # refused (nothing switched on) by now
            be.close()
            hw = [f.servo.dxl_id for f in exc.report.faults if f.kind == "hardware_error"]
            if hw:
                stops.append({"report_time": t, "tick": t, "stop_time": t, "hw_ids": hw,
                              "reason": f"at connect: {exc.report.reason}"})
                try:
                    be.reboot(hw)
                except HardwareError:
                    be.close()
        except HardwareError:
            be.close()
            time.sleep(0.05)
    raise HardwareError("could not reconnect in 100 attempts")


def check_goals(log, boundaries, be, config) -> tuple[int, int]:  # noqa: ANN001
    """(bad goals, goals checked) in the emulator's goal log."""
    tm = config.tick_map()
    ends = np.sort(np.stack([tm.to_ticks(be.limits.q_min), tm.to_ticks(be.limits.q_max)]), 0)
    step = tm.delta_ticks(be.limits.v_max * be.control_dt) + 1.0
    bounds = np.sort(np.array(boundaries))
    bad = checked = 0
    for k, i in enumerate(be.ids):
        entries = log.get(i, [])
        if not entries:
            continue
        t = np.array([e[0] for e in entries])
        g = np.array([e[1] for e in entries], dtype=float)
        out = (g < ends[0, k] - 1) | (g > ends[1, k] + 1)
        session = np.searchsorted(bounds, t)
        same = session[1:] == session[:-1]
        jump = np.abs(np.diff(g)) > step[k]
        bad += int(out.sum() + (jump & same).sum())
        checked += len(g)
    return bad, checked


def main() -> None:  # noqa: C901 - one benchmark loop
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2000 cycles (< 60 s)")
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    ap.add_argument("--cycles", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trace", type=int, default=0,
                    help="print the transactions of this many cycles whose state read failed")
    args = ap.parse_args()
    logging.basicConfig(level=logging.CRITICAL)
    logging.getLogger(__name__).setLevel(logging.WARNING)
    n_cycles = args.cycles or (2000 if args.quick else 10000)
    rng = np.random.default_rng(args.seed)

    rig = load_rig()
    be, emu = emulated_backend(rig, mode="process", options=EmulatorOptions(seed=args.seed),
                               slack_ms=4.0)
    config, dt = be.config, be.control_dt
    be.bus_trace = deque(maxlen=100_000)  # every failed read of the run, for the summary
    inj = Injector(emu, be.ids, np.random.default_rng(args.seed + 1), mean_gap_s=2.0)
    cycles = crashes = reconnect_failures = 0
    stops: list[dict] = []
    boundaries: list[float] = []
    since_recovery = 0
    t_start = time.monotonic()
    try:
        boundaries.append(time.monotonic())
        reconnect_failures += connect(be, stops)
        emu.sync()
        boundaries.append(time.monotonic())
        emu.set_faults(drop_rate=0.05, corrupt_rate=0.01)
        inj.start()
        while cycles < n_cycles:
            try:
                if not be.connected:
                    emu.sync()  # the stop's writes are in the log before the new session
                    boundaries.append(time.monotonic())
                    reconnect_failures += connect(be, stops)
                    since_recovery = 0
                be.wait_for_tick()
                be.send_positions(target(rig, be.limits, time.monotonic() - t_start, rng))
                cycles += 1
                since_recovery += 1
                if cycles % 2000 == 0:
                    print(f"{cycles} cycles, {len(stops)} stops, "
                          f"{time.monotonic() - t_start:.0f} s",
                          file=sys.stderr, flush=True)
                if since_recovery >= 25:
                    inj.ready.set()
            except ServoFaultError as exc:
                inj.ready.clear()
                report = exc.report
                stop_events = [e for e in be.events if e.kind == "stop"]
                stops.append({
                    "report_time": report.time,
                    "tick": be.last_tick,
                    "stop_time": stop_events[-1].time if stop_events else float("nan"),
                    "hw_ids": [f.servo.dxl_id for f in report.faults if f.kind == "hardware_error"],
                    "reason": report.reason,
                })
                boundaries.append(report.time)
                since_recovery = 0
                if stops[-1]["hw_ids"]:
                    try:
                        emu.sync()
                        boundaries.append(time.monotonic())
                        be.reboot()
                    except HardwareError:
                        be.close()
                else:
                    be.close()
            except HardwareError:
                be.close()
            except Exception:  # noqa: BLE001 - counting crashes is what this benchmark does
                logging.getLogger(__name__).exception("crash")
                crashes += 1
                be.close()
    finally:
        inj.done.set()
        inj.join(timeout=2)
        be.close()
        emu.sync()
        log = emu.goal_log()
        stats = emu.stats()
        events = inj.events()
        emu.stop()
    wall = time.monotonic() - t_start

    bad, checked = check_goals(log, boundaries, be, config)
    hw_inj = [(i, t) for kind, i, t in events if kind == "hw"]
    latencies, in_one, late = [], 0, []
    for dxl_id, t_inj in hw_inj:
        match = [s for s in stops if dxl_id in s["hw_ids"] and s["report_time"] >= t_inj]
        if not match:
            continue
        s = match[0]
        latencies.append(s["stop_time"] - t_inj)
        if s["tick"] - t_inj <= dt and s["stop_time"] - s["tick"] <= dt:
            in_one += 1
        else:
            late.append((dxl_id, t_inj, s))
    def print_trace(c: dict) -> None:
        print(f"  failed read from {c['started']:.4f} (deadline "
              f"+{(c['deadline'] - c['started']) * 1e3:.1f} ms, timeout cap {c['cap_ms']} ms, "
              f"complete: {c.get('complete')}, alerts: {c.get('alerts')})")
        for t0, t1, what, ids, outcome in c["steps"]:
            print(f"    +{(t0 - c['started']) * 1e3:6.2f} ms {what} {list(ids)}: "
                  f"{outcome} ({(t1 - t0) * 1e3:.2f} ms)")

    for c in [c for c in be.bus_trace if not c.get("complete")][: args.trace]:
        print_trace(c)
    for dxl_id, t_inj, s in late:
        print(f"late: servo {dxl_id} fault at {t_inj:.4f}, tick {s['tick']:.4f} "
              f"(+{(s['tick'] - t_inj) * 1e3:.1f} ms), stop {s['stop_time']:.4f} "
              f"(+{(s['stop_time'] - t_inj) * 1e3:.1f} ms): {s['reason']}")
        for c in be.bus_trace:
            if t_inj - dt <= c["started"] <= s["stop_time"]:
                print_trace(c)
    detect = []
    for kind, dxl_id, t_sil in events:
        if kind != "silent":
            continue
        ev = [e.time for e in be.events
              if e.kind == "unresponsive" and dxl_id in e.ids and e.time >= t_sil]
        detect.append(ev[0] - t_sil if ev else float("inf"))
    n_silent = len(detect)
    silent_ms = max(detect) * 1e3 if detect else float("nan")
    comm_stops = sum(1 for s in stops if not s["hw_ids"])

    print(f"{cycles} cycles at {1 / dt:.0f} Hz in {wall:.0f} s; emulator: {stats['replies']} "
          f"replies, {stats['dropped']} dropped, {stats['corrupted']} corrupted")
    print(f"goals checked: {checked}, bad goals: {bad}, crashes: {crashes}")
    print(f"safe stops: {len(stops)} ({len(stops) - comm_stops} hardware error, {comm_stops} "
          f"communication), failed reconnect attempts: {reconnect_failures}")
    print(f"hardware errors injected: {len(hw_inj)}, stopped in the first cycle after the fault: "
          f"{in_one}; fault -> stop max {max(latencies, default=float('nan')) * 1e3:.1f} ms, "
          f"median {np.median(latencies) * 1e3 if latencies else float('nan'):.1f} ms")
    failed = list(be.bus_trace)
    recovered = sum(1 for c in failed if c.get("complete"))
    by_fallback = sum(1 for c in failed if not c.get("complete") and c.get("alerts"))
    print(f"cycles whose first state read failed: {len(failed)}; state complete after "
          f"retries: {recovered}; hardware errors found by the fallback (no state): "
          f"{by_fallback}")
    print(f"silent servos: {n_silent}, detected within 2 periods: "
          f"{sum(d <= 2 * dt for d in detect)}, worst {silent_ms:.1f} ms")
    if args.json:
        print(json.dumps({
            "cycles": cycles,
            "bad_goals": bad,
            "crashes": crashes,
            "safe_stops": len(stops),
            "hw_errors": len(hw_inj),
            "hw_errors_stopped_in_one_period": in_one,
            "hw_error_stop_ms_max": round(max(latencies, default=float("nan")) * 1e3, 2),
            "silent_servos": n_silent,
            "silent_servo_detect_ms": round(silent_ms, 2),
            "goals_checked": checked,
            "comm_safe_stops": comm_stops,
            "failed_first_reads": len(failed),
            "failed_first_reads_recovered": recovered,
            "hw_errors_found_without_state": by_fallback,
        }))


if __name__ == "__main__":
    main()
