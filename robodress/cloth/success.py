"""Did the body part get through? The alignment's crossing test and piercing.

- :func:`feature_crossed` is the seed's alignment test: the segment from the
  effector's parent joint to its centre crosses the feature's best-fit plane inside
  the feature's outline projected on that plane. It judges a hand entering an open,
  near-planar opening; whether a limb is dressed at the end is topological (a folded
  rim fools a plane): see :mod:`robodress.cloth.limb_link`.
- :func:`pierced` tells a pierced cloth from an aligned one: the crossing test alone
  cannot, when the effector pushed through between vertices.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

Capsule = tuple[ArrayLike, ArrayLike, float]


def best_fit_plane(points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares plane through points (k, 3).

    Returns:
        centroid: Shape (3,) [m].
        axes: Rows are two in-plane unit axes, then the unit normal. Shape (3, 3).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    centroid = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centroid)
    return centroid, vt


def feature_crossed(loop_points: ArrayLike, seg_start: ArrayLike, seg_end: ArrayLike) -> bool:
    """Whether a segment passes through a feature loop (the seed's success test).

    The loop's best-fit plane is found by SVD and the loop projected onto it; the
    segment must cross the plane (end points on opposite sides, or one on it) at a
    point inside the projected polygon (even-odd rule, so a non-planar loop whose
    projection folds over itself counts its overlaps as outside).

    Args:
        loop_points: Feature loop vertices in order, world [m]. Shape (k, 3), k >= 3.
        seg_start: Parent joint of the effector, world [m]. Shape (3,).
        seg_end: Centre of the effector, world [m]. Shape (3,).
    """
    pts = np.asarray(loop_points, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(seg_start, dtype=np.float64).reshape(3)
    b = np.asarray(seg_end, dtype=np.float64).reshape(3)
    centroid, axes = best_fit_plane(pts)
    sa, sb = float((a - centroid) @ axes[2]), float((b - centroid) @ axes[2])
    if sa * sb > 0.0 or sa == sb:
        return False
    hit = a + (sa / (sa - sb)) * (b - a)
    return _inside_polygon((hit - centroid) @ axes[:2].T, (pts - centroid) @ axes[:2].T)


def _inside_polygon(point: NDArray[np.float64], poly: NDArray[np.float64]) -> bool:
    """Even-odd test of a 2-D point against a closed polygon (k, 2)."""
    x, y = point
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddle = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return bool(np.count_nonzero(straddle & (x_cross > x)) % 2)


PIERCE_DEPTH = 0.01  # [m] how far inside a capsule's surface an edge must pass to pierce it


def piercing_edges(
    vertices: ArrayLike,
    edges: ArrayLike,
    capsules: Sequence[Capsule],
    depth: float = PIERCE_DEPTH,
) -> NDArray[np.int64]:
    """Indices of cloth edges that run through a capsule.

    An edge runs through when both its ends are outside the capsule but the segment
    passes at least ``depth`` inside its surface (closer to the axis than
    ``radius - depth``). Cloth lying on a limb does not count: its straight edges cut
    the curved surface by a few millimetres (a 2 cm edge on a 3.5 cm radius sags
    1.5 mm), and contact lets them sink a little further.

    Args:
        vertices: Cloth positions, world [m]. Shape (n, 3).
        edges: Vertex index pairs. Shape (e, 2).
        capsules: Each (p0 (3,), p1 (3,), radius [m]), the axis from p0 to p1.
        depth: How far inside the surface an edge must pass to count [m].

    Returns:
        Sorted unique edge indices. Shape (j,).
    """
    vt = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64).T)  # (3, n)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    a, b = vt.take(e[:, 0], axis=1), vt.take(e[:, 1], axis=1)  # (3, e)
    mid = 0.5 * (a + b)
    half = 0.5 * np.sqrt(_dot(b - a, b - a))
    found = [np.empty(0, dtype=np.int64)]
    for p0, p1, radius in capsules:
        c0 = np.asarray(p0, dtype=np.float64).reshape(3, 1)
        c1 = np.asarray(p1, dtype=np.float64).reshape(3, 1)
        # an edge can come within radius of the axis only if its midpoint is that close
        near = np.flatnonzero(_point_segment_distance(mid, c0, c1) < radius + half)
        if len(near) == 0:
            continue
        na, nb = a[:, near], b[:, near]
        outside = (_point_segment_distance(na, c0, c1) >= radius) & (
            _point_segment_distance(nb, c0, c1) >= radius
        )
        core = max(radius - depth, 0.0)
        through = outside & (segment_distance(na.T, nb.T, c0[:, 0], c1[:, 0]) < core)
        found.append(near[through])
    return np.unique(np.concatenate(found))


def pierced(
    vertices: ArrayLike, edges: ArrayLike, capsules: Sequence[Capsule], depth: float = PIERCE_DEPTH
) -> bool:
    """Whether any cloth edge runs through any capsule (see :func:`piercing_edges`)."""
    return bool(len(piercing_edges(vertices, edges, capsules, depth)))


def _dot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise dot products of coordinate-major arrays (3, k). Shape (k,)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _point_segment_distance(
    p: NDArray[np.float64], c0: NDArray[np.float64], c1: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distance of points p (3, k) to the segment c0-c1 (each (3, 1)) [m]. Shape (k,)."""
    d = c1 - c0
    dd = float(_dot(d, d)[0])
    r = p - c0
    t = np.minimum(np.maximum(_dot(r, d) / dd, 0.0), 1.0) if dd > 0.0 else 0.0
    q = r - t * d
    return np.sqrt(_dot(q, q))


def segment_distance(
    a: NDArray[np.float64], b: NDArray[np.float64], c0: NDArray[np.float64], c1: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Closest distance between segments a[i]-b[i] (e, 3) and one segment c0-c1 (3,) [m].

    Shape (e,). Follows Ericson, Real-Time Collision Detection, 5.1.9.
    """
    d1 = b - a
    d2 = c1 - c0
    r = a - c0
    aa = np.einsum("ij,ij->i", d1, d1)
    ee = float(d2 @ d2)
    ff = r @ d2
    eps = 1e-18
    if ee <= eps:  # the capsule is a sphere
        s = np.clip(-np.einsum("ij,ij->i", r, d1) / np.where(aa > eps, aa, 1.0), 0.0, 1.0)
        s = np.where(aa > eps, s, 0.0)
        return np.linalg.norm(a + s[:, None] * d1 - c0, axis=1)
    cc = np.einsum("ij,ij->i", d1, r)
    bb = d1 @ d2
    denom = aa * ee - bb * bb
    s = np.clip((bb * ff - cc * ee) / np.where(denom > eps, denom, 1.0), 0.0, 1.0)
    s = np.where(denom > eps, s, 0.0)
    t = (bb * s + ff) / ee
    # clamp t to [0, 1] and recompute s for the clamped t
    t_lo, t_hi = t < 0.0, t > 1.0
    safe_aa = np.where(aa > eps, aa, 1.0)
    s = np.where(t_lo, np.clip(-cc / safe_aa, 0.0, 1.0), s)
    s = np.where(t_hi, np.clip((bb - cc) / safe_aa, 0.0, 1.0), s)
    s = np.where(aa > eps, s, 0.0)
    t = np.clip(t, 0.0, 1.0)
    t = np.where(aa > eps, t, np.clip(ff / ee, 0.0, 1.0))
    p = a + s[:, None] * d1
    q = c0 + t[:, None] * d2
    return np.linalg.norm(p - q, axis=1)
