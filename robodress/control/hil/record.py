"""What a session records.

``bus.jsonl``, ``session.log``, ``failed_reads.jsonl``, ticks across phases, the result.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

from robodress.control.controller import RunResult
from robodress.control.hil.backend import HilBackend
from robodress.control.hil.keys import OperatorStop, StopKeys
from robodress.control.ticklog import TickLog


class TickRecorder:
    """Per tick: servo telemetry and new bus events to ``bus.jsonl``; the stop keys."""

    def __init__(self, backend: HilBackend, path: Path, keys: StopKeys) -> None:
        self.backend, self.keys = backend, keys
        self.fh: IO[str] = path.open("w")
        self._events = 0
        self.offset = 0

    def __call__(self, tick: int, record: dict[str, Any]) -> None:
        be = self.backend
        line: dict[str, Any] = {
            "tick": tick + self.offset,
            "t": record["t"],
            "tick_ms": record.get("tick_ms"),
        }
        tel = be.telemetry
        if tel is not None:
            line.update(
                temperature_max=float(tel.temperature.max()),
                voltage_min=float(tel.voltage.min()),
                hardware_error=[int(i) for i, b in zip(be.ids, tel.hardware_error) if b],
            )
        new = be.events[self._events :]
        if new:
            line["events"] = [{"kind": e.kind, "ids": list(e.ids), "detail": e.detail} for e in new]
            self._events = len(be.events)
        self.fh.write(json.dumps(line) + "\n")
        if self.keys.event.is_set():
            raise OperatorStop(self.keys.reason)

    def close(self) -> None:
        self.fh.close()


class SessionLog:
    """``session.log`` in the run folder: the package's log at INFO while the session runs."""

    def __init__(self, run_dir: Path) -> None:
        self.handler = logging.FileHandler(run_dir / "session.log")
        self.handler.setFormatter(
            logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
        )
        self.logger = logging.getLogger("robodress")
        self.level = self.logger.level
        self.logger.addHandler(self.handler)
        if self.logger.getEffectiveLevel() > logging.INFO:
            self.logger.setLevel(logging.INFO)

    def close(self) -> None:
        self.logger.removeHandler(self.handler)
        self.logger.setLevel(self.level)
        self.handler.close()


class Ticks(TickLog):
    """The tick log of a session run in phases: tick numbers continue across them."""

    offset = 0

    def write(self, record: dict[str, Any]) -> None:
        if "tick" in record:
            record = {**record, "tick": record["tick"] + self.offset}
        super().write(record)


def merge(a: RunResult, b: RunResult) -> RunResult:
    return RunResult(
        b.completed,
        a.outcomes + b.outcomes,
        b.failure,
        b.reason,
        a.ticks + b.ticks,
        a.sim_seconds + b.sim_seconds,
        a.wall_seconds + b.wall_seconds,
        a.overruns + b.overruns,
        a.clips + b.clips,
    )


def result_json(r: RunResult) -> dict[str, Any]:
    return {
        "completed": r.completed,
        "failure": r.failure,
        "reason": r.reason,
        "ticks": r.ticks,
        "session_seconds": r.sim_seconds,
        "wall_seconds": r.wall_seconds,
        "overruns": r.overruns,
        "clips": r.clips,
        "actions": [o.__dict__ for o in r.outcomes],
    }


def write_failed_reads(path: Path, trace: Iterable[dict]) -> int:
    """Write the transactions of the state reads that did not get everything; their count.

    One line per read: when it started and its deadline [s, monotonic], the packet
    timeout cap then and for the next read (lifted after a failure) [ms], whether it
    ended complete, and each transaction (start, end, what, ids, outcome): after a stop
    for failed cycles, this tells lost replies from late ones.
    """
    n = 0
    with path.open("w") as f:
        for read in trace:
            line = {
                "started": read["started"],
                "deadline": read["deadline"],
                "cap_ms": read["cap_ms"],
                "next_cap_ms": read.get("next_cap_ms"),
                "complete": read.get("complete"),
                "alerts": {str(k): v for k, v in read.get("alerts", {}).items()},
                "steps": [
                    {"t0": t0, "t1": t1, "what": what, "ids": list(ids), "detail": detail}
                    for t0, t1, what, ids, detail in read["steps"]
                ],
            }
            f.write(json.dumps(line) + "\n")
            n += 1
    return n
