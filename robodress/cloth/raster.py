"""Exact cube-map rasterisation in direction space, vectorised with numpy.

For corners q0, q1, q2 relative to the eye, the ray along d hits the triangle iff the
triple products ``lambda_k = e_k . d`` with ``e = (q1 x q2, q2 x q0, q0 x q1)`` share a
sign; ``lambda / sum(lambda)`` are then the hit's barycentric coordinates and its ray
parameter is ``t = (q0 . e_0) / sum(lambda)``. On a cube face the pixel ray is
``d = forward + x right + y up``, so each ``lambda_k`` is linear in the image
coordinates (x, y): every pixel row of a triangle is an exact interval of x, found
without testing pixels one by one, and ``1 / t`` is linear too (the z-buffer key).

Numpy is much faster on 1-D arrays than on reductions or fancy indexing over short
trailing axes, so the code keeps one coordinate per array and uses ``np.take``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Rows: forward, right, up of each cube face in the effector frame. Shape (6, 3, 3).
FACE_BASES = np.array(
    [
        [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        [[-1, 0, 0], [0, -1, 0], [0, 0, 1]],
        [[0, 1, 0], [0, 0, 1], [1, 0, 0]],
        [[0, -1, 0], [0, 0, -1], [1, 0, 0]],
        [[0, 0, 1], [1, 0, 0], [0, 1, 0]],
        [[0, 0, -1], [-1, 0, 0], [0, 1, 0]],
    ],
    dtype=np.float64,
)
_AXIS = np.abs(FACE_BASES).argmax(axis=2)  # (6, 3) each basis row is a signed unit axis
_SIGN = FACE_BASES.sum(axis=2)  # (6, 3)
_BASES18 = FACE_BASES.reshape(18, 3).T  # (3, 18): effector frame -> all faces' coordinates
_SIGN9 = np.tile(_SIGN, (1, 3))  # (6, 9): sign of (forward, right, up), for each edge k
_ROW9 = (np.arange(3)[None, :, None] * 3 + _AXIS[:, None, :]).reshape(6, 9)  # row of e
_FRU = np.arange(3)[:, None]  # forward, right, up offsets within a face's 3 rows
_EPS_Z = 1e-7  # [m] straddling triangles are clipped this far in front of a face's eye
_NO_HIT = np.iinfo(np.int64).min


@dataclass(frozen=True)
class Hits:
    """The first hit of every covered pixel.

    Attributes:
        pixel: Flat pixel id ``(face * res + v) * res + u``. Shape (h,).
        tri: Triangle hit. Shape (h,).
        value: Value interpolated at the hit (+inf on opaque triangles). Shape (h,).
        t: Ray parameter along the unnormalised ray ``forward + x right + y up``.
    """

    pixel: IntArray
    tri: IntArray
    value: FloatArray
    t: FloatArray


def pixel_centres(res: int) -> FloatArray:
    """Image coordinates of pixel centres, -1..1. Shape (res,)."""
    return (2.0 * np.arange(res) + 1.0) / res - 1.0


def rasterise(
    p: FloatArray,
    f: IntArray,
    vals: FloatArray,
    eye: FloatArray,
    rot: FloatArray,
    res: int,
    cull: bool,
    opaque: NDArray[np.bool_] | None = None,
) -> Hits:
    """First hit of every pixel-centre ray of the cube map, with its value.

    Args:
        p: Vertex positions, world [m]. Shape (n, 3).
        f: Triangles. Shape (m, 3).
        vals: Per-vertex values; a triangle with a non-finite corner value reads +inf.
            Shape (n,).
        eye: Ray origin, world [m]. Shape (3,).
        rot: R_world_eff. Shape (3, 3).
        res: Pixels per face side.
        cull: Skip triangles facing away from the eye.
        opaque: Triangles that read +inf and are never culled (occluders). Shape (m,).
    """
    fc = (rot @ _BASES18).T @ (p - eye).T  # (18, n): each face's (forward, right, up)
    e, nq0, f0, f1, f2 = _edge_planes(fc, f, cull, opaque)
    tri, face, u0, u1, v0, v1 = _boxes(fc, f0, f1, f2, nq0 < 0.0, res)
    coef = e.reshape(-1).take((_ROW9[face] * len(f) + tri[:, None]).T)  # (9, c)
    coef *= _SIGN9[face].T
    combo, v, u_lo, u_hi = _row_spans(coef, v0, v1, u0, u1, res)

    # per candidate, sum(lambda) / nq0 = 1 / t and sum(vals_k lambda_k) are linear in x, y
    inv_nq0 = 1.0 / nq0.take(tri)
    s = [(coef[j] + coef[3 + j] + coef[6 + j]) for j in range(3)]
    w = [sj * inv_nq0 for sj in s]
    corner = [vals.take(fk.take(tri)) for fk in (f0, f1, f2)]
    bad = ~(np.isfinite(corner[0]) & np.isfinite(corner[1]) & np.isfinite(corner[2]))
    if opaque is not None:
        bad |= opaque.take(tri)
    corner = [np.where(bad, 0.0, ck) for ck in corner]
    num = [
        corner[0] * coef[j] + corner[1] * coef[3 + j] + corner[2] * coef[6 + j] for j in range(3)
    ]

    # expand row spans to pixels
    count = np.maximum(u_hi - u_lo + 1, 0)
    total = int(count.sum())
    entry = np.arange(len(count)).repeat(count)
    u = np.arange(total) - (count.cumsum() - count - u_lo).repeat(count)
    centres = pixel_centres(res)
    yv = centres.take(v)
    row_w = w[0].take(combo) + w[2].take(combo) * yv
    xu = centres.take(u)
    depth_key = row_w.take(entry) + (w[1].take(combo)).take(entry) * xu
    pixel = ((face.take(combo) * res + v) * res).take(entry) + u

    # z-buffer on the largest 1 / t (the nearest hit); ties go to the highest pair index
    key = (depth_key.astype(np.float32).view(np.int32).astype(np.int64) << 32) | np.arange(total)
    zbuf = np.full(6 * res * res, _NO_HIT)
    np.maximum.at(zbuf, pixel, key)
    covered = _nz(zbuf != _NO_HIT)
    win = zbuf.take(covered) & 0xFFFFFFFF
    win_entry = entry.take(win)
    c = combo.take(win_entry)
    x, y = xu.take(win), yv.take(win_entry)
    s_win = s[0].take(c) + s[1].take(c) * x + s[2].take(c) * y
    value = (num[0].take(c) + num[1].take(c) * x + num[2].take(c) * y) / s_win
    value[bad.take(c)] = np.inf
    win_tri = tri.take(c)
    return Hits(covered, win_tri, value, nq0.take(win_tri) / s_win)


def _edge_planes(
    fc: FloatArray,
    f: IntArray,
    cull: bool,
    opaque: NDArray[np.bool_] | None,
) -> tuple[FloatArray, FloatArray, IntArray, IntArray, IntArray]:
    """Triple-product vectors e (9, m), rows ``3 k + axis``, and ``nq0`` (< 0 = facing).

    Back faces kept (``cull=False``) and occluders seen from behind are flipped so
    that a hit always has every lambda <= 0.
    """
    x, y, z = fc[0], fc[1], fc[2]  # face +x: forward, right, up are the effector axes
    f0, f1, f2 = np.ascontiguousarray(f.T)
    x0, y0, z0 = x.take(f0), y.take(f0), z.take(f0)
    x1, y1, z1 = x.take(f1), y.take(f1), z.take(f1)
    x2, y2, z2 = x.take(f2), y.take(f2), z.take(f2)
    e = np.empty((9, len(f)))
    pairs = ((x1, y1, z1, x2, y2, z2), (x2, y2, z2, x0, y0, z0), (x0, y0, z0, x1, y1, z1))
    for k, (ax, ay, az, bx, by, bz) in enumerate(pairs):
        np.subtract(ay * bz, az * by, out=e[3 * k])
        np.subtract(az * bx, ax * bz, out=e[3 * k + 1])
        np.subtract(ax * by, ay * bx, out=e[3 * k + 2])
    nq0 = x0 * e[0] + y0 * e[1] + z0 * e[2]
    flip = nq0 > 0.0
    if cull:
        flip = flip & opaque if opaque is not None else None
    if flip is not None and flip.any():
        e[:, flip] *= -1.0
        nq0[flip] *= -1.0
    return e, nq0, f0, f1, f2


def _boxes(
    fc: FloatArray,
    f0: IntArray,
    f1: IntArray,
    f2: IntArray,
    facing: NDArray[np.bool_],
    res: int,
) -> tuple[IntArray, IntArray, IntArray, IntArray, IntArray, IntArray]:
    """(triangle, face) candidates with their pixel boxes, empty boxes dropped.

    A triangle whose corners share a cube face lies inside that face's cone (a convex
    cone) and gets one box; the others get one box per face, clipped in front of it.

    Returns:
        tri, face, u0, u1, v0, v1: Candidates and inclusive pixel ranges. Shape (c,).
    """
    n = fc.shape[1]
    vface = fc[0::3].argmax(axis=0)  # the face whose forward axis is largest
    own = fc.reshape(-1).take((vface * 3 + _FRU) * n + np.arange(n))  # (3, n)
    img = own[1:] / np.maximum(own[0], 1e-300)  # (2, n) image coordinates on the own face
    tf0, tf1, tf2 = vface.take(f0), vface.take(f1), vface.take(f2)
    whole = (tf0 == tf1) & (tf1 == tf2)

    t_in = _nz(facing & whole)
    a, b, c = (img.take(fk.take(t_in), axis=1) for fk in (f0, f1, f2))
    lo = np.minimum(np.minimum(a, b), c)  # (2, c): x, y
    hi = np.maximum(np.maximum(a, b), c)
    tri, face = t_in, tf0.take(t_in)

    t_st = _nz(facing & ~whole)
    if len(t_st):
        corners = fc.take(np.concatenate([f0.take(t_st), f1.take(t_st), f2.take(t_st)]), axis=1)
        # (face, coordinate, corner, s) -> (coordinate, corner, face-major pair)
        corners = corners.reshape(6, 3, 3, -1).transpose(1, 2, 0, 3).reshape(3, 3, -1)
        seen = _nz((corners[0] > _EPS_Z).any(axis=0))  # (face, triangle) with a corner ahead
        s_lo, s_hi = _clipped_boxes(corners.take(seen, axis=2))
        tri = np.concatenate([tri, t_st.take(seen % len(t_st))])
        face = np.concatenate([face, seen // len(t_st)])
        lo, hi = np.concatenate([lo, s_lo], axis=1), np.concatenate([hi, s_hi], axis=1)

    first, last = _pixel_range(lo, hi, res)
    np.maximum(first, 0, out=first)
    np.minimum(last, res - 1, out=last)
    keep = _nz((last[0] >= first[0]) & (last[1] >= first[1]))
    tri, face = tri.take(keep), face.take(keep)
    first, last = first.take(keep, axis=1), last.take(keep, axis=1)
    return tri, face, first[0], last[0], first[1], last[1]


def _pixel_range(lo: FloatArray, hi: FloatArray, res: int) -> tuple[IntArray, IntArray]:
    """First and last pixel index whose centre lies in [lo, hi] (image coordinates)."""
    half = 0.5 * res
    first = np.ceil(lo.clip(-2.0, 2.0) * half + (half - 0.5)).astype(np.int64)
    last = np.floor(hi.clip(-2.0, 2.0) * half + (half - 0.5)).astype(np.int64)
    return first, last


def _clipped_boxes(corners: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Image-plane boxes of (triangle, face) pairs, clipped just in front of the eye.

    Args:
        corners: Each pair's (forward, right, up) at each corner. Shape (3, 3, c).

    Returns:
        lo, hi: Box bounds (x row, y row), +-inf where no part is in front.
        Shape (2, c) each.
    """
    z, xy = corners[0], corners[1:]
    zn, xyn = z[[1, 2, 0]], xy[:, [1, 2, 0]]
    front = z > _EPS_Z
    cross = front != (zn > _EPS_Z)
    w = np.where(cross, (z - _EPS_Z) / np.where(cross, z - zn, 1.0), 0.0)
    proj = xy / np.where(front, z, 1.0)
    clip = (xy + w * (xyn - xy)) * (1.0 / _EPS_Z)
    lo = np.minimum(np.where(front, proj, np.inf), np.where(cross, clip, np.inf)).min(axis=1)
    hi = np.maximum(np.where(front, proj, -np.inf), np.where(cross, clip, -np.inf)).max(axis=1)
    return lo, hi


def _row_spans(
    coef: FloatArray, v0: IntArray, v1: IntArray, u0: IntArray, u1: IntArray, res: int
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """Exact pixel interval of each candidate on each row of its box.

    ``coef`` (9, c) holds ``(a_k, b_k, c_k)`` of each ``lambda_k``. On row y,
    ``lambda_k = (a_k + c_k y) + b_k x <= 0`` bounds x from one side.

    Returns:
        combo, v, u_lo, u_hi: Candidate, row and inclusive column range per row
        (u_hi < u_lo when the row misses the triangle). Shape (r,).
    """
    rows = v1 - v0 + 1
    combo = np.arange(len(rows)).repeat(rows)
    v = np.arange(int(rows.sum())) - (rows.cumsum() - rows - v0).repeat(rows)
    y = pixel_centres(res).take(v)
    cc = coef.take(combo, axis=1)  # (9, r)
    b = cc[1::3]
    rest = cc[0::3] + cc[2::3] * y
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = -rest / b
    lo = np.where(b < 0.0, bound, -np.inf).max(axis=0)
    hi = np.where(b > 0.0, bound, np.inf).min(axis=0)
    lo[((b == 0.0) & (rest > 0.0)).any(axis=0)] = np.inf  # a row wholly outside an edge
    first, last = _pixel_range(lo, hi, res)
    u_lo = np.maximum(first, u0.take(combo))
    u_hi = np.minimum(last, u1.take(combo))
    return combo, v, u_lo, u_hi


def _nz(mask: NDArray[np.bool_]) -> IntArray:
    """Indices of True entries of a 1-D mask (np.flatnonzero without its wrappers)."""
    return mask.nonzero()[0]
