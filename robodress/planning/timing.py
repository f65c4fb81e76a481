"""Time a joint path within each joint's speed and acceleration limits, at the control rate.

The path is a polyline (the smoothed planner output). Along each segment the
path speed follows a trapezoid bounded by the tightest joint's speed and
acceleration; at each vertex the speed is capped so the jump in joint velocity
stays within one tick of acceleration (``a_max * dt``), which is what the
per-tick command box of :mod:`robodress.safety` allows. The profile is sampled
every ``dt``; the result is then replayed through the exact
:func:`robodress.safety.command_box` rule, and slowed down uniformly until no
sample would be clipped (so the safety filter never changes it). Samples lie on
the path; the first is the start and the last the goal, exactly. Given an edge
check, the straight steps between samples (which cut the corners of vertices
they straddle) are checked too, and the motion comes to rest exactly on any
vertex whose cut is not free.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from robodress.errors import PlanningError
from robodress.safety import JointLimits, command_box

_MARGIN = 0.97  # fraction of the speed and acceleration limits the profile aims for
_SLOWDOWN = 1.15  # time stretch per failed replay without a vertex near the clip
_CORNER_SLOWDOWN = 0.8  # corner speed factor per failed replay near a vertex
_MAX_TRIES = 60
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Trajectory:
    """Joint positions sampled at the control period.

    Attributes:
        t: Sample times [s], shape (N,), t[k] = k * dt.
        q: Joint vectors [rad], shape (N, nq); q[0] is the path's start, q[-1] its goal.
    """

    t: np.ndarray
    q: np.ndarray

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return float(self.t[-1])


def _vertex_speeds(
    u: np.ndarray,
    lengths: np.ndarray,
    vs: np.ndarray,
    acc: np.ndarray,
    limits: JointLimits,
    dt: float,
    caps: np.ndarray,
) -> np.ndarray:
    """Largest path speed at each vertex (0 at both ends) [rad/s], shape (n,).

    ``caps`` (shape (n,)) scales each vertex's corner speed (lowered where a replay clipped).
    """
    n = len(lengths) + 1
    v = np.zeros(n)
    if n > 2:
        jump = np.abs(u[1:] - u[:-1])  # (n - 2, nq)
        with np.errstate(divide="ignore"):
            corner = np.where(jump > 0, _MARGIN * limits.a_max * dt / jump, np.inf).min(axis=1)
        v[1:-1] = np.minimum(corner, np.minimum(vs[:-1], vs[1:])) * caps[1:-1]
    for k in range(n - 1):
        v[k + 1] = min(v[k + 1], np.sqrt(v[k] ** 2 + 2.0 * acc[k] * lengths[k]))
    for k in range(n - 2, -1, -1):
        v[k] = min(v[k], np.sqrt(v[k + 1] ** 2 + 2.0 * acc[k] * lengths[k]))
    return v


def _segment_profiles(
    lengths: np.ndarray, v: np.ndarray, vs: np.ndarray, acc: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Trapezoid of each segment: (peak speed, accel time, cruise time, decel time)."""
    v0, v1 = v[:-1], v[1:]
    peak = np.minimum(vs, np.sqrt((2.0 * acc * lengths + v0**2 + v1**2) / 2.0))
    peak = np.maximum(peak, np.maximum(v0, v1))
    t1 = (peak - v0) / acc
    t3 = (peak - v1) / acc
    d1 = (peak**2 - v0**2) / (2.0 * acc)
    d3 = (peak**2 - v1**2) / (2.0 * acc)
    t2 = np.maximum(lengths - d1 - d3, 0.0) / peak
    return peak, t1, t2, t3


def _arc_length_at(
    times: np.ndarray,
    v0: np.ndarray,
    peak: np.ndarray,
    acc: np.ndarray,
    t1: np.ndarray,
    t2: np.ndarray,
    t3: np.ndarray,
    start_t: np.ndarray,
    cum: np.ndarray,
) -> np.ndarray:
    """Arc length along the path at each time (times shape (N,))."""
    seg = np.clip(np.searchsorted(start_t, times, side="right") - 1, 0, len(v0) - 1)
    tau = np.clip(times - start_t[seg], 0.0, t1[seg] + t2[seg] + t3[seg])
    a, p, s0 = acc[seg], peak[seg], v0[seg]
    ta, tc = t1[seg], t2[seg]
    in1 = np.minimum(tau, ta)
    s = s0 * in1 + 0.5 * a * in1**2
    in2 = np.clip(tau - ta, 0.0, tc)
    s += p * in2
    in3 = np.clip(tau - ta - tc, 0.0, None)
    s += p * in3 - 0.5 * a * in3**2
    return np.minimum(cum[seg] + s, cum[seg + 1])


def _clipped_ticks(q: np.ndarray, limits: JointLimits, dt: float) -> np.ndarray:
    """Ticks whose sample the safety filter would clip (tick len(q) = holding the goal).

    Replays :func:`robodress.safety.command_box` for every tick at once: while nothing is
    clipped, the filter's last command and velocity are the trajectory's own.
    """
    nxt = np.concatenate([q[1:], q[-1:]])
    vel = np.concatenate([np.zeros((1, q.shape[1])), np.diff(q, axis=0) / dt])
    first = command_box(limits, q[0], vel[0], dt, use_acceleration=False)
    rest = command_box(limits, q[1:], vel[1:], dt, use_acceleration=True)
    lower = np.vstack([first.lower[None], rest.lower])
    upper = np.vstack([first.upper[None], rest.upper])
    bad = np.any((nxt < lower - 1e-12) | (nxt > upper + 1e-12), axis=1)
    return np.flatnonzero(bad) + 1


def _sample_piece(
    P: np.ndarray, limits: JointLimits, dt: float, stretch: float, caps: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Sample one piece (rest to rest) of a polyline; (q (m, nq), arc length (m,)).

    The profile is stretched by ``stretch`` and its duration rounded up to whole ticks, so
    the first and last samples are the piece's ends exactly.
    """
    D = np.diff(P, axis=0)
    lengths = np.linalg.norm(D, axis=1)
    u = D / lengths[:, None]
    with np.errstate(divide="ignore"):
        au = np.abs(u)
        vs = _MARGIN * np.where(au > 0, limits.v_max / au, np.inf).min(axis=1)
        acc = _MARGIN * np.where(au > 0, limits.a_max / au, np.inf).min(axis=1)
    v = _vertex_speeds(u, lengths, vs, acc, limits, dt, caps)
    peak, t1, t2, t3 = _segment_profiles(lengths, v, vs, acc)
    start_t = np.concatenate([[0.0], np.cumsum(t1 + t2 + t3)])
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    total = start_t[-1]
    n_ticks = max(1, int(np.ceil(total * stretch / dt - 1e-9)))
    times = np.arange(n_ticks + 1) * (total / n_ticks)  # profile time of each tick
    s = _arc_length_at(times, v[:-1], peak, acc, t1, t2, t3, start_t, cum)
    s[-1] = cum[-1]
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(lengths) - 1)
    frac = np.clip((s - cum[seg]) / lengths[seg], 0.0, 1.0)
    q = P[seg] + frac[:, None] * D[seg]
    q[0], q[-1] = P[0], P[-1]
    return q, s


ChordCheck = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (A, B) full vectors -> (K,) bool


class HasQ(Protocol):
    """Anything with waypoints ``q`` of shape (n, nq), e.g. a JointPath."""

    @property
    def q(self) -> np.ndarray: ...


def time_parameterize(
    path: HasQ | np.ndarray, limits: JointLimits, dt: float, chord_check: ChordCheck | None = None
) -> Trajectory:
    """Sample a path at period ``dt`` within the speed and acceleration limits.

    Args:
        path: A :class:`~robodress.planning.planner.JointPath` or waypoints, shape (n, nq).
        limits: Joint limits of all nq joints: a backend's ``limits`` (at its one speed
            scale, which its filter and the metrics use too), or ``JointLimits.from_rig(rig)``.
        dt: Control period [s] (``rig.control_dt``).
        chord_check: Optional batched edge check over full joint vectors. Samples lie on
            the path, but the straight step between two samples cuts the corner of a
            vertex between them; with a check, every such step is verified and the path
            comes to rest exactly on any vertex whose cut is not free.

    Returns:
        The trajectory; fed tick by tick to a :class:`robodress.safety.CommandFilter` reset at
        its first sample, no command is clipped, and holding the last sample is safe too.

    Raises:
        PlanningError: ``invalid_input`` for a bad path or period, ``timing_failed`` if no
            slowed-down profile passes the replay (not expected for paths inside the limits).
    """
    P = np.asarray(getattr(path, "q", path), dtype=float)
    if P.ndim != 2 or P.shape[1] != len(limits.v_max) or not np.all(np.isfinite(P)) or dt <= 0:
        raise PlanningError("invalid_input", "path must be finite (n, nq) and dt > 0")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(P, axis=0), axis=1) > 1e-12])
    P = P[keep]
    if len(P) == 1:
        return Trajectory(np.zeros(1), P.copy())
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    stops = {0, len(P) - 1}
    stretch = 1.0
    caps = np.ones(len(P))
    for _ in range(_MAX_TRIES):
        bounds = sorted(stops)
        qs, ss = [P[:1]], [np.zeros(1)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            q, s = _sample_piece(P[a : b + 1], limits, dt, stretch, caps[a : b + 1])
            qs.append(q[1:])
            ss.append(s[1:] + cum[a])
        q, s = np.concatenate(qs), np.concatenate(ss)
        bad = _clipped_ticks(q, limits, dt)
        if len(bad):
            # Slow down at the vertices inside each clipped tick's window (the corners whose
            # velocity jumps add up), and everywhere only when a clip has no vertex near it.
            s_ext = np.concatenate([s, s[-1:]])
            lo, hi = s_ext[np.maximum(bad - 2, 0)], s_ext[bad]
            near = (cum[None, 1:-1] >= lo[:, None] - 1e-12) & (
                cum[None, 1:-1] <= hi[:, None] + 1e-12
            )
            caps[1:-1][near.any(axis=0)] *= _CORNER_SLOWDOWN
            if not near.any(axis=1).all():
                stretch *= _SLOWDOWN
            continue
        if chord_check is None:
            return Trajectory(np.arange(len(q)) * dt, q)
        bad = np.flatnonzero(~np.asarray(chord_check(q[:-1], q[1:]), dtype=bool))
        if len(bad) == 0:
            return Trajectory(np.arange(len(q)) * dt, q)
        new: set[int] = set()
        for k in bad:
            inner = np.flatnonzero((cum > s[k] + 1e-12) & (cum < s[k + 1] - 1e-12))
            new.update(int(i) for i in inner)
        if not new - stops:
            raise PlanningError("timing_failed", "a step between samples on one segment collides")
        stops |= new
        log.debug("timing: resting on %d vertices whose corner cuts collide", len(new))
    raise PlanningError("timing_failed", "no timing of the path passes the safety filter")
