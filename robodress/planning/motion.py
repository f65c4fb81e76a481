"""Conservative edge checks: a straight joint-space segment is certified, not sampled.

A space that gives clearances (per pair, shape (N, P)) and a rate bound
(``weights``, shape (P, d): |c_p(q + dq) - c_p(q)| <= weights @ |dq|) makes every
valid configuration the centre of a free "bubble": along a segment with
direction ``delta`` nothing can collide within ``t < min_p c_p / (weights @ |delta|)_p``.
An edge is accepted when bubbles cover it; otherwise it is split where the
bubbles leave a gap, and all splits of all edges are evaluated together in one
batch per round. Near contact the bubbles shrink; there an interval is
accepted when both ends are valid and no joint moves more than ``resolution``
[rad] across it (default 1e-3 rad, five times finer than the 0.005 rad recheck).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

DEFAULT_RESOLUTION = 1e-3  # [rad]
_MAX_SPLIT = 8  # most new points per uncovered gap and round


class ClearanceSpace(Protocol):
    """What :class:`MotionChecker` needs from a configuration space."""

    lower: np.ndarray
    upper: np.ndarray
    weights: np.ndarray
    fixed_clearance: float

    def clearances(self, Q: np.ndarray) -> np.ndarray:
        """Clearance of every pair [m], shape (N, P), for Q of shape (N, d)."""

    def min_clearance(self, Q: np.ndarray) -> np.ndarray:
        """Smallest clearance per configuration (constant pairs included), shape (N,)."""


class MotionChecker:
    """Validity of configurations and certified validity of straight segments.

    Args:
        space: The clearance space (e.g. :class:`robodress.planning.collision.SphereChecker`).
        resolution: Largest joint step [rad] accepted without a covering bubble.

    Attributes:
        states_checked: Number of configurations evaluated so far (for benchmarks).
    """

    def __init__(self, space: ClearanceSpace, resolution: float = DEFAULT_RESOLUTION) -> None:
        self.space = space
        self.resolution = float(resolution)
        self.states_checked = 0

    def is_valid(self, Q: np.ndarray) -> np.ndarray:
        """Collision-free and within limits, shape (N,) bool, for Q of shape (N, d)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        self.states_checked += len(Q)
        inside = np.all((Q >= self.space.lower) & (Q <= self.space.upper), axis=1)
        return inside & (self.space.min_clearance(Q) >= 0.0)

    def _bubbles(self, Q: np.ndarray, rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Validity and bubble radius (in segment-parameter units) of states on segments.

        Args:
            Q: States, shape (N, d).
            rate: weights @ |delta| of each state's segment, shape (N, P).
        """
        self.states_checked += len(Q)
        c = self.space.clearances(Q)
        low = c.min(axis=1) if c.shape[1] else np.full(len(Q), np.inf)
        inside = np.all((Q >= self.space.lower - 1e-12) & (Q <= self.space.upper + 1e-12), axis=1)
        valid = (low >= 0.0) & inside & (self.space.fixed_clearance >= 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(rate > 0.0, np.maximum(c, 0.0) / rate, np.inf)
        rho = ratio.min(axis=1) if ratio.shape[1] else np.full(len(Q), np.inf)
        return valid, rho

    def segments_valid(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Whether each segment A[k] -> B[k] is collision-free, shape (K,) bool.

        Args:
            A: Segment starts [rad], shape (K, d).
            B: Segment ends [rad], shape (K, d).
        """
        A = np.atleast_2d(np.asarray(A, dtype=float))
        B = np.atleast_2d(np.asarray(B, dtype=float))
        k = len(A)
        if k == 0:
            return np.zeros(0, dtype=bool)
        D = B - A
        rate = np.abs(D) @ self.space.weights.T  # (K, P)
        span = np.abs(D).max(axis=1)
        ends = np.concatenate([A, B])
        seg_of = np.concatenate([np.arange(k), np.arange(k)])
        valid, rho = self._bubbles(ends, rate[seg_of])
        alive = valid[:k] & valid[k:]
        seg = np.arange(k)
        t0, t1 = np.zeros(k), np.ones(k)
        r0, r1 = rho[:k], rho[k:]
        while True:
            open_ = alive[seg] & (r0 + r1 < t1 - t0) & ((t1 - t0) * span[seg] > self.resolution)
            if not open_.any():
                break
            seg, t0, t1, r0, r1 = seg[open_], t0[open_], t1[open_], r0[open_], r1[open_]
            # Fill each gap between the end bubbles with m points, m from the bubbles' size
            # (fewer rounds of batched evaluation than bisection).
            lo, gap = t0 + r0, (t1 - r1) - (t0 + r0)
            size = np.maximum(np.minimum(r0, r1), 1e-9)
            m = np.clip(np.ceil(gap / (2.0 * size)), 1, _MAX_SPLIT).astype(int)
            owner = np.repeat(np.arange(len(seg)), m)
            rank = np.arange(len(owner)) - np.repeat(np.cumsum(m) - m, m)
            tm = lo[owner] + gap[owner] * (rank + 0.5) / m[owner]
            ok, rm = self._bubbles(A[seg[owner]] + tm[:, None] * D[seg[owner]], rate[seg[owner]])
            alive[seg[owner[~ok]]] = False
            # New intervals: (t0, p_0), (p_0, p_1), ..., (p_last, t1) for each old interval.
            first = rank == 0
            last = rank == m[owner] - 1
            prev_t = np.where(first, t0[owner], np.roll(tm, 1))
            prev_r = np.where(first, r0[owner], np.roll(rm, 1))
            seg_new = np.concatenate([seg[owner], seg[owner[last]]])
            t0 = np.concatenate([prev_t, tm[last]])
            t1 = np.concatenate([tm, t1[owner[last]]])
            r0 = np.concatenate([prev_r, rm[last]])
            r1 = np.concatenate([rm, r1[owner[last]]])
            seg = seg_new
        return alive

    def valid_prefix(self, a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
        """Waypoints from ``a`` toward ``b`` up to the first piece that collides.

        The line is cut into pieces on which no joint moves more than ``step`` [rad];
        all pieces are certified in one batch.

        Returns:
            The end points of the valid pieces in order, shape (k, d); ``b`` is the last
            row when the whole segment is free, and k == 0 when the first piece collides.
        """
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        n = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        t = np.linspace(0.0, 1.0, n + 1)
        pts = a + t[:, None] * (b - a)
        pts[-1] = b
        ok = self.segments_valid(pts[:-1], pts[1:])
        bad = np.flatnonzero(~ok)
        last = n if len(bad) == 0 else int(bad[0])
        return pts[1 : last + 1]

    def path_valid(self, path: np.ndarray) -> bool:
        """Whether every segment of a path (shape (n, d)) is certified free."""
        path = np.atleast_2d(path)
        if len(path) == 1:
            return bool(self.is_valid(path)[0])
        return bool(self.segments_valid(path[:-1], path[1:]).all())
