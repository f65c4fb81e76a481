"""Keep the garment's points: drop the robot's and the body's, crop to the workspace.

The robot and the body are known geometry at the frame's time: capsules (p0, p1, radius)
in the world (a sphere is a capsule with ``p0 == p1``). A point inside a capsule grown
by ``margin`` is not cloth. Pure numpy; the capsule test is two matrix products for all
points and capsules at once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Capsule = tuple[np.ndarray, np.ndarray, float]
#: Consecutive points tested together against a capsule's bounding test.
CHUNK = 16


def capsule_arrays(capsules: Sequence[Capsule]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Capsules as arrays: p0 (m, 3), p1 (m, 3), radius (m,)."""
    if len(capsules) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    p0 = np.array([np.asarray(c[0], float).reshape(3) for c in capsules])
    p1 = np.array([np.asarray(c[1], float).reshape(3) for c in capsules])
    r = np.array([float(c[2]) for c in capsules])
    return p0, p1, r


def capsule_clearance(points: np.ndarray, capsules: Sequence[Capsule]) -> np.ndarray:
    """Signed distance of each point to the nearest capsule's surface [m] (< 0 inside).

    Args:
        points: Points [m], shape (k, 3).
        capsules: (p0 (3,), p1 (3,), radius) each, world frame [m].

    Returns:
        Shape (k,); ``inf`` when there are no capsules.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(capsules) == 0 or len(points) == 0:
        return np.full(len(points), np.inf)
    d2, r = _capsule_sq_distances(points, *capsule_arrays(capsules))
    return np.min(np.sqrt(d2) - r, axis=1)


def _segment_sq_distance(
    points: np.ndarray, a: np.ndarray, ba: np.ndarray, inv: np.ndarray
) -> np.ndarray:
    """Squared distance from points to segments ``a + t ba`` (broadcast shapes (..., 3))."""
    pa = points - a
    t = np.clip(np.einsum("...j,...j->...", pa, ba) * inv, 0.0, 1.0)
    diff = pa - t[..., None] * ba
    return np.einsum("...j,...j->...", diff, diff)


def _capsule_sq_distances(
    points: np.ndarray, p0: np.ndarray, p1: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Squared distance of every point to every capsule's axis, shape (k, m); and r."""
    ba = p1 - p0
    baba = np.einsum("ij,ij->i", ba, ba)
    inv = np.where(baba > 1e-16, 1.0 / np.maximum(baba, 1e-16), 0.0)
    return _segment_sq_distance(points[:, None, :], p0[None], ba[None], inv[None]), r


def _hits(
    points: np.ndarray, p0: np.ndarray, p1: np.ndarray, r: np.ndarray, margin: np.ndarray
) -> np.ndarray:
    """Which points lie within ``r + margin`` of some capsule axis, shape (k,) bool.

    Points are tested in chunks of :data:`CHUNK` consecutive points (neighbouring pixels
    when the cloud comes from an image): a chunk's bounding sphere decides for the whole
    chunk against a capsule when it is wholly inside or wholly clear, and only the
    chunks that straddle a capsule's surface are tested point by point.

    Args:
        points: Shape (k, 3) [m].
        p0: Capsule ends, shape (m, 3) [m].
        p1: Capsule ends, shape (m, 3) [m].
        r: Radii, shape (m,) [m].
        margin: Per point, shape (k,) [m].
    """
    k = len(points)
    n_chunks = -(-k // CHUNK)
    pad = n_chunks * CHUNK - k
    if pad:
        points = np.concatenate([points, np.repeat(points[-1:], pad, axis=0)])
        margin = np.concatenate([margin, np.repeat(margin[-1:], pad)])
    chunks = points.reshape(n_chunks, CHUNK, 3)
    margins = margin.reshape(n_chunks, CHUNK)
    centers = chunks.mean(axis=1)
    rel = chunks - centers[:, None]
    rho = np.sqrt(np.max(np.einsum("ijk,ijk->ij", rel, rel), axis=1))
    ba = p1 - p0
    baba = np.einsum("ij,ij->i", ba, ba)
    inv = np.where(baba > 1e-16, 1.0 / np.maximum(baba, 1e-16), 0.0)
    dc = np.sqrt(_segment_sq_distance(centers[:, None, :], p0[None], ba[None], inv[None]))
    lo = r[None, :] + margins.min(axis=1)[:, None]  # (n_chunks, m)
    hi = r[None, :] + margins.max(axis=1)[:, None]
    inside = np.any(dc + rho[:, None] <= lo, axis=1)  # (n_chunks,)
    straddle = (dc - rho[:, None] < hi) & ~inside[:, None]
    hit = np.repeat(inside, CHUNK)
    ci, cj = np.nonzero(straddle)
    if len(ci):
        pts = chunks[ci]  # (p, CHUNK, 3)
        d2 = _segment_sq_distance(pts, p0[cj][:, None], ba[cj][:, None], inv[cj][:, None])
        close = d2 < (r[cj][:, None] + margins[ci]) ** 2  # (p, CHUNK)
        flat = (ci[:, None] * CHUNK + np.arange(CHUNK)[None]).reshape(-1)
        hit[flat[close.reshape(-1)]] = True
    return hit[:k]


def segment_cloth(
    points: np.ndarray,
    capsules: Sequence[Capsule],
    workspace: tuple[np.ndarray, np.ndarray] | None,
    margin: float | np.ndarray,
) -> np.ndarray:
    """Which points are cloth: inside the workspace box and clear of every capsule.

    Args:
        points: World points [m], shape (k, 3). Neighbouring pixels next to each other
            (as :func:`~robodress.perception.pointcloud.frame_cloud` gives them) make the
            test fastest; any order gives the same answer.
        capsules: Robot and body capsules (p0 (3,), p1 (3,), radius) at the frame's time,
            world frame [m]; a sphere has ``p0 == p1``.
        workspace: (lo (3,), hi (3,)) corners of the axis-aligned box to keep [m], or None.
        margin: Points closer than this to a capsule's surface are dropped too [m] (it
            covers the depth noise on the limbs and the robot model's error): one value,
            or one per point, shape (k,) (stereo noise grows with the depth squared).

    Returns:
        Mask of the cloth points, shape (k,) bool.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    keep = np.ones(len(points), dtype=bool)
    if workspace is not None:
        lo, hi = (np.asarray(a, dtype=float).reshape(3) for a in workspace)
        keep = np.all((points >= lo) & (points <= hi), axis=1)
    if len(capsules) == 0 or not keep.any():
        return keep
    p0, p1, r = capsule_arrays(capsules)
    idx = np.flatnonzero(keep)
    margins = np.broadcast_to(np.asarray(margin, dtype=float), (len(points),))[idx]
    keep[idx[_hits(points[idx], p0, p1, r, np.ascontiguousarray(margins))]] = False
    return keep


def push_out_of_capsules(
    points: np.ndarray, capsules: Sequence[Capsule], clearance: float = 0.0
) -> np.ndarray:
    """Points moved out of every capsule grown by ``clearance``, perpendicular to its axis.

    A point inside a capsule keeps its coordinate along the capsule's axis and moves
    away from the axis line until it is on the (grown) surface: beside the cylinder
    that is the cylinder's radius, over an end cap the radius of the cap's circle at
    that height. Cloth a limb slides into is pushed aside, as a sleeve opens around a
    hand, rather than shoved ahead of the limb's end. Capsules are handled one after
    the other (a point in two overlapping capsules ends outside the last one).

    Args:
        points: Points [m], shape (n, 3).
        capsules: (p0 (3,), p1 (3,), radius) each [m]; a sphere has ``p0 == p1``.
        clearance: Extra distance outside the surface [m].

    Returns:
        The moved points, shape (n, 3) (a copy).
    """
    out = np.array(points, dtype=float).reshape(-1, 3)
    if len(capsules) == 0 or len(out) == 0:
        return out
    p0, p1, r = capsule_arrays(capsules)
    ba = p1 - p0
    baba = np.einsum("ij,ij->i", ba, ba)
    inv = np.where(baba > 1e-16, 1.0 / np.maximum(baba, 1e-16), 0.0)
    reach = r + clearance
    d2 = _segment_sq_distance(out[:, None, :], p0[None], ba[None], inv[None])
    for j in np.flatnonzero(np.any(d2 < reach[None] ** 2, axis=0)):
        pa = out - p0[j]
        length = np.sqrt(baba[j])
        if length < 1e-9:  # a sphere: push from its centre
            foot = np.broadcast_to(p0[j], out.shape)
            need = np.full(len(out), reach[j])
            axis = None
        else:
            axis = ba[j] / length
            s = pa @ axis  # coordinate along the axis [m]
            foot = p0[j] + s[:, None] * axis
            beyond = np.maximum(np.maximum(-s, s - length), 0.0)  # height over a cap
            need = np.sqrt(np.maximum(reach[j] ** 2 - beyond**2, 0.0))
        off = out - foot
        dist = np.linalg.norm(off, axis=1)
        inside = (d2[:, j] < reach[j] ** 2) & (dist < need)
        if not inside.any():
            continue
        off_in, dist_in = off[inside], dist[inside]
        degenerate = dist_in < 1e-12  # on the axis: any perpendicular will do
        if degenerate.any():
            ref = np.array([1.0, 0.0, 0.0]) if axis is None else _perpendicular(axis)
            off_in[degenerate] = ref
            dist_in[degenerate] = 1.0
        out[inside] = foot[inside] + off_in * (need[inside] / dist_in)[:, None]
    return out


def _perpendicular(axis: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to a unit ``axis``."""
    trial = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    v = np.cross(axis, trial)
    return v / np.linalg.norm(v)
