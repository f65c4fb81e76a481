"""The tick log: one JSON object per control tick (JSON Lines).

Schema of each line (units: rad, rad/s, m, s):

``tick`` int, ``t`` backend time, ``action`` label, ``kind`` action kind,
``q`` measured positions (nq), ``qd`` measured velocities (nq), ``q_cmd`` the
command sent (nq), ``clipped`` indices the safety filter clipped, ``held`` lag
guard hold or a braking write, ``scale`` the speed scale in force (the limits are
then ``v_max * scale`` and ``a_max * scale**2``), ``give_ways`` the safety filter's
count of acceleration give-ways so far, ``stop`` on the ticks of a stop ramp (why),
``step_ms`` wall time of the action's step, ``tick_ms`` wall time of the whole tick,
``info`` the action's own numbers (alignment: ``goal_dir``,
``goal_value`` geodesic distance of the picked point, ``ik_ms``, ``reached``;
``stale`` when the cloth estimate was too old to use). With ``cloth_source: camera``
a tick that read a frame also has ``camera``: ``stamp`` of the frame, ``ok`` (the
estimator accepted it), ``points`` cloth points used, ``ms`` frame-to-mesh time.

A first line ``{"header": ...}`` names the task, rig, joints and control period
(``dt``) and carries each joint's ``v_max`` and ``a_max`` at full speed.

Every log checks its own commands as it is written (:class:`LimitCheck`: first and
second differences of ``q_cmd`` against the scaled limits, on the values before
rounding), apart from the ticks after a hardware fault (:meth:`TickLog.mark_fault`).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from robodress.errors import SafetyError

log = logging.getLogger(__name__)

#: Relative slack of the limit check: floating-point rounding of the filter's own bounds.
CHECK_TOLERANCE = 1e-6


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


@dataclass
class LimitCheck:
    """Commanded speed and acceleration against the scaled limits, over a tick log.

    Attributes:
        ticks: Ticks checked.
        max_speed_ratio: Largest |first difference| / (v_max * scale * dt), any joint.
        max_accel_ratio: Largest |second difference| / (a_max * scale**2 * dt**2), any joint.
        violations: One line per tick over a limit (the first 20).
        count: Ticks over a limit.
        unchecked: Commands written with no limits known (nothing to check against).
    """

    ticks: int = 0
    max_speed_ratio: float = 0.0
    max_accel_ratio: float = 0.0
    violations: list[str] = field(default_factory=list)
    count: int = 0
    unchecked: int = 0

    @property
    def ok(self) -> bool:
        return self.count == 0


class TickLog:
    """Append-only JSONL writer (or an in-memory list when ``path`` is None).

    The limits come from the header (``v_max``, ``a_max``, ``dt``) or :meth:`set_limits`
    (the controller sets them from its backend when the header has none). ``slack`` [rad]
    is added to every difference's bound: 0 for commands as sent, the rounding of the
    file's numbers when a written log is checked again (:func:`check_ticklog`).
    """

    def __init__(self, path: Path | None, slack: float = 0.0) -> None:
        self.path = path
        self.slack = slack
        self._fh: IO[str] | None = None
        self.records: list[dict[str, Any]] = []
        self.check = LimitCheck()
        self._limits: tuple[np.ndarray, np.ndarray, float] | None = None
        self._names: list[str] = []
        self._last: tuple[np.ndarray, np.ndarray | None] | None = None
        self._faulted = False
        self.closed = False
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = path.open("w")

    def set_limits(self, v_max: np.ndarray, a_max: np.ndarray, dt: float,
                   names: list[str] | None = None) -> None:
        """The full-speed limits [rad/s], [rad/s^2] (shape (nq,)) and period [s] to check."""
        self._limits = (np.asarray(v_max, float), np.asarray(a_max, float), float(dt))
        self._names = list(names or [])

    @property
    def has_limits(self) -> bool:
        return self._limits is not None

    def mark_fault(self) -> None:
        """A hardware fault happened: later ticks are not checked (the servos' own stop)."""
        self._faulted = True

    def write(self, record: dict[str, Any]) -> None:
        header = record.get("header")
        if isinstance(header, dict) and "v_max" in header and "a_max" in header:
            self.set_limits(header["v_max"], header["a_max"], header["dt"], header.get("joints"))
        if "q_cmd" in record:
            self._check(record)
        clean = _clean(record)
        self.records.append(clean)
        if self._fh is not None:
            self._fh.write(json.dumps(clean) + "\n")

    def _check(self, record: dict[str, Any]) -> None:
        if self._limits is None or self._faulted:
            self._last = None
            self.check.unchecked += self._limits is None and not self._faulted
            return
        v_max, a_max, dt = self._limits
        q = np.asarray(record["q_cmd"], dtype=float)
        scale = float(record.get("scale", 1.0))
        last, self._last = self._last, (q, None)
        self.check.ticks += 1
        if last is None:
            return
        v = (q - last[0]) / dt
        self._last = (q, v)
        slack = self.slack / dt
        speed = float(np.max(np.maximum(np.abs(v) - slack, 0.0) / (v_max * scale)))
        self.check.max_speed_ratio = max(self.check.max_speed_ratio, speed)
        accel = 0.0
        if last[1] is not None:
            ratio = np.maximum(np.abs(v - last[1]) - 2 * slack, 0.0) / dt / (a_max * scale**2)
            accel = float(ratio.max())
            self.check.max_accel_ratio = max(self.check.max_accel_ratio, accel)
        if speed > 1 + CHECK_TOLERANCE or accel > 1 + CHECK_TOLERANCE:
            self.check.count += 1
            if len(self.check.violations) < 20:
                k = int(np.argmax(np.abs(v) / v_max)) if speed > accel else int(np.argmax(ratio))
                name = self._names[k] if k < len(self._names) else f"joint {k}"
                self.check.violations.append(
                    f"tick {record.get('tick')} ({record.get('action')}): {name} at "
                    f"{speed:.3f} of its speed limit, {accel:.3f} of its acceleration limit"
                )

    def close(self) -> None:
        """Close the file; :attr:`check` then holds the verdict on every command written."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self.closed = True
        if not self.check.ok:
            log.error("tick log %s: %d ticks break the speed or acceleration limit: %s",
                      self.path or "(in memory)", self.check.count,
                      "; ".join(self.check.violations[:5]))


#: Slack [rad] of a check on a written log: its numbers are rounded to 1e-6.
FILE_SLACK = 1.0e-6


def check_ticklog(path: Path) -> LimitCheck:
    """Check a written tick log's commands against the limits in its header again."""
    log = TickLog(None, slack=FILE_SLACK)
    with path.open() as fh:
        for line in fh:
            rec = json.loads(line)
            if rec.get("fault"):
                log.mark_fault()
            log.write(rec)
    if not log.has_limits:
        raise SafetyError(f"{path}: the header has no v_max, a_max and dt to check against")
    return log.check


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
