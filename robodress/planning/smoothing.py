"""Shortening and smoothing of a collision-free joint-space path.

Every operation only replaces pieces of the path by straight segments that a
batched edge check (``segments_valid(A, B) -> (K,) bool``) certified, so the
result stays collision-free. Candidate edges of one round are checked together.

- :func:`reduce_vertices`: from each kept vertex jump to the farthest vertex it sees.
- :func:`shortcut`: random shortcuts between points inside segments, many per round.
- :func:`cut_corners`: Chaikin corner cutting where the cut is free, which turns the
  polyline's sharp corners into many small turns (a smooth path to time).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

SegmentsValid = Callable[[np.ndarray, np.ndarray], np.ndarray]
_MAX_CANDIDATES = 48


def path_length(path: np.ndarray) -> float:
    """L2 length of a polyline in joint space [rad], path shape (n, d)."""
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def reduce_vertices(path: np.ndarray, segments_valid: SegmentsValid) -> np.ndarray:
    """Greedy visibility shortcut: keep only vertices the previous kept one cannot skip.

    Args:
        path: Waypoints, shape (n, d); the first and last rows are kept exactly.
        segments_valid: Batched edge check.
    """
    n = len(path)
    keep = [0]
    i = 0
    while i < n - 1:
        far = np.arange(i + 2, n)
        if len(far) > _MAX_CANDIDATES:  # the farthest ones and an even spread of the rest
            far = np.unique(
                np.concatenate(
                    [
                        far[-_MAX_CANDIDATES // 2 :],
                        np.linspace(i + 2, n - 1, _MAX_CANDIDATES // 2).astype(int),
                    ]
                )
            )
        best = i + 1
        if len(far):
            ok = segments_valid(np.repeat(path[i][None], len(far), axis=0), path[far])
            if ok.any():
                best = int(far[np.flatnonzero(ok)[-1]])
        keep.append(best)
        i = best
    return path[keep]


def _points_at(path: np.ndarray, cum: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points at arc lengths ``s`` and the index of the segment each lies on."""
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(path) - 2)
    length = cum[seg + 1] - cum[seg]
    u = np.where(length > 0, (s - cum[seg]) / np.where(length > 0, length, 1.0), 0.0)
    return path[seg] + u[:, None] * (path[seg + 1] - path[seg]), seg


def shortcut(
    path: np.ndarray,
    segments_valid: SegmentsValid,
    rng: np.random.Generator,
    rounds: int = 12,
    per_round: int = 16,
    min_gain: float = 1e-3,
) -> np.ndarray:
    """Random shortcuts between points on different segments, checked in batches.

    Each round draws ``per_round`` pairs of arc lengths, keeps those that shorten the path
    by more than ``min_gain`` [rad], checks their straight segments together and applies
    the valid ones that do not overlap (largest gain first). Stops after ``rounds`` or two
    rounds without a gain.
    """
    idle = 0
    for _ in range(rounds):
        if len(path) < 3 or idle >= 2:
            break
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        s = np.sort(rng.uniform(0.0, cum[-1], size=(per_round, 2)), axis=1)
        pa, sa = _points_at(path, cum, s[:, 0])
        pb, sb = _points_at(path, cum, s[:, 1])
        gain = (s[:, 1] - s[:, 0]) - np.linalg.norm(pb - pa, axis=1)
        cand = np.flatnonzero((sb > sa) & (gain > min_gain))
        if len(cand) == 0:
            idle += 1
            continue
        ok = segments_valid(pa[cand], pb[cand])
        cand = cand[ok]
        if len(cand) == 0:
            idle += 1
            continue
        idle = 0
        chosen: list[int] = []
        for c in cand[np.argsort(-gain[cand])]:
            if all(s[c, 1] <= s[o, 0] or s[c, 0] >= s[o, 1] for o in chosen):
                chosen.append(int(c))
        chosen.sort(key=lambda c: s[c, 0])
        pieces, i = [], 0
        for c in chosen:
            pieces.append(path[i : sa[c] + 1])
            pieces.append(np.stack([pa[c], pb[c]]))
            i = sb[c] + 1
        pieces.append(path[i:])
        path = _drop_repeats(np.concatenate(pieces))
    return path


def cut_corners(
    path: np.ndarray,
    segments_valid: SegmentsValid,
    rounds: int = 4,
    fraction: float = 0.25,
) -> np.ndarray:
    """Chaikin corner cutting, kept only where the cut segment is free.

    Each round replaces every interior vertex v (neighbours u, w) by the two points
    v + f (u - v) and v + f (w - v), f = ``fraction``, when the segment between them is
    certified free; otherwise v stays. The first and last rows never move.
    """
    for _ in range(rounds):
        n = len(path)
        if n < 3:
            break
        v = path[1:-1]
        before = v + fraction * (path[:-2] - v)
        after = v + fraction * (path[2:] - v)
        ok = segments_valid(before, after)
        rows = [path[:1]]
        for k in range(n - 2):
            rows.append(np.stack([before[k], after[k]]) if ok[k] else v[k][None])
        rows.append(path[-1:])
        path = _drop_repeats(np.concatenate(rows))
    return path


def _drop_repeats(path: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """Remove consecutive duplicate rows (keeps the first and the last row)."""
    if len(path) < 2:
        return path
    step = np.linalg.norm(np.diff(path, axis=0), axis=1)
    keep = np.concatenate([[True], step > tol])
    keep[-1] = True
    out = path[keep]
    if len(out) >= 2 and np.linalg.norm(out[-1] - out[-2]) <= tol:
        out = np.delete(out, -2, axis=0)
    return out
