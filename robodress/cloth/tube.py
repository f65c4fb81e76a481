"""Ring lattices: the building block of tube-shaped garments.

A tube is a stack of vertex rings of equal size. Successive rings are rotated by half
a step, so the strip between two rings is made of near-equilateral triangles when the
ring spacing is sqrt(3)/2 of the spacing around the ring.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]


def ring_count(n_vertices: int, length: float, mean_radius: float) -> int:
    """Vertices per ring so a near-equilateral tube has about ``n_vertices`` in total.

    With k per ring the spacing around is s = 2 pi r / k and between rings sqrt(3)/2 s,
    so n = k (L / (sqrt(3)/2 s) + 1) = k^2 L / (sqrt(3) pi r) + k.
    """
    a = length / (math.sqrt(3.0) * math.pi * mean_radius)
    k = (-1.0 + math.sqrt(1.0 + 4.0 * a * n_vertices)) / (2.0 * a)
    return max(6, round(k))


def ring_spacing(n_around: int, mean_radius: float) -> float:
    """Spacing between rings [m] that makes the triangles near-equilateral."""
    return math.sqrt(3.0) / 2.0 * 2.0 * math.pi * mean_radius / n_around


def stitch_rings(a: IntArray, b: IntArray, b_shift: float) -> IntArray:
    """Triangles joining ring ``a`` to the next ring ``b`` of the same size.

    Both rings run the same way around. Faces are oriented so that, with the rings
    counter-clockwise about an axis and ``b`` further along the axis's negative
    direction, normals point away from the axis.

    Args:
        a: Vertex indices of the first ring. Shape (k,).
        b: Vertex indices of the next ring. Shape (k,).
        b_shift: Where ``b[i]`` sits around the ring relative to ``a[i]``, in steps:
            +0.5 (between a[i] and a[i+1]), -0.5 (between a[i-1] and a[i]) or 0.

    Returns:
        Shape (2k, 3).
    """
    a1, b1 = np.roll(a, -1), np.roll(b, -1)
    if b_shift > 0.0:
        tris = [np.stack([a, b, a1], 1), np.stack([a1, b, b1], 1)]
    elif b_shift < 0.0:
        tris = [np.stack([a, b1, a1], 1), np.stack([a, b, b1], 1)]
    else:
        tris = [np.stack([a, b, b1], 1), np.stack([a, b1, a1], 1)]
    return np.concatenate(tris, axis=0).astype(np.int64)


def stitch_stack(rings: IntArray, offsets: NDArray[np.floating]) -> IntArray:
    """Triangles of a whole stack of rings.

    Args:
        rings: Vertex indices, one ring per row. Shape (r, k).
        offsets: Angular offset of each ring in steps (0 or 0.5). Shape (r,).

    Returns:
        Shape (2k (r - 1), 3).
    """
    parts = [
        stitch_rings(rings[j], rings[j + 1], float(offsets[j + 1] - offsets[j]))
        for j in range(len(rings) - 1)
    ]
    return np.concatenate(parts, axis=0)


def ring_stations(segments: list[tuple[float, float]], spacing: float) -> NDArray[np.float64]:
    """Ring positions along an axis with a ring exactly at every segment end.

    Args:
        segments: Consecutive (start, end) positions along the axis [m].
        spacing: Target spacing between rings [m].

    Returns:
        Positions, first segment's start to last segment's end. Shape (r,).
    """
    out = [np.array([segments[0][0]])]
    for start, end in segments:
        count = max(1, round(abs(end - start) / spacing))
        out.append(np.linspace(start, end, count + 1)[1:])
    return np.concatenate(out)
