"""The tick log: one JSON object per control tick (JSON Lines).

Schema of each line (units: rad, rad/s, m, s):

``tick`` int, ``t`` backend time, ``action`` label, ``kind`` action kind,
``q`` measured positions (nq), ``qd`` measured velocities (nq), ``q_cmd`` the
command sent (nq), ``clipped`` indices the safety filter clipped, ``held`` lag
guard hold, ``step_ms`` wall time of the action's step, ``tick_ms`` wall time of
the whole tick, ``info`` the action's own numbers (alignment: ``goal_dir``,
``goal_value`` geodesic distance of the picked point, ``ik_ms``, ``reached``;
``stale`` when the cloth estimate was too old to use). With ``cloth_source: camera``
a tick that read a frame also has ``camera``: ``stamp`` of the frame, ``ok`` (the
estimator accepted it), ``points`` cloth points used, ``ms`` frame-to-mesh time.

A first line ``{"header": ...}`` names the task, rig, joints and control period.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO, Any

import numpy as np


def _clean(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return [round(float(x), 6) for x in value.ravel()]
    if isinstance(value, (np.floating, float)):
        return round(float(value), 6)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


class TickLog:
    """Append-only JSONL writer (or an in-memory list when ``path`` is None)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._fh: IO[str] | None = None
        self.records: list[dict[str, Any]] = []
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = path.open("w")

    def write(self, record: dict[str, Any]) -> None:
        clean = _clean(record)
        self.records.append(clean)
        if self._fh is not None:
            self._fh.write(json.dumps(clean) + "\n")

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def read_ticklog(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Read a tick log: (header, tick records)."""
    header: dict[str, Any] = {}
    ticks = []
    with path.open() as fh:
        for line in fh:
            rec = json.loads(line)
            if "header" in rec:
                header = rec["header"]
            else:
                ticks.append(rec)
    return header, ticks
