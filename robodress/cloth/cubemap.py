"""Cube-map rendering of per-vertex values seen from a point, and the intermediate goal.

The seed renders the geodesic-coloured cloth into a six-face cube map around the end
effector and moves toward the brightest (smallest-distance) pixel. This is an exact
rasteriser in direction space: a pixel's ray through the effector hits a triangle
when the three triple products ``(q_i x q_j) . d`` share a sign (q are the corners
relative to the eye), and the normalised triple products are the hit's barycentric
coordinates. It returns what casting every pixel-centre ray would (same first hit,
same interpolated value), up to floating-point ties.

Per face the candidate pixels of a triangle are the pixel centres inside the bounding
box of its projection (clipped at the face's image plane where the triangle passes
beside the eye), so the work grows with the covered area, not with pixels x triangles.

Faces, in the effector frame ``R_world_eff`` columns (x, y, z), ordered
``+x, -x, +y, -y, +z, -z``: see :data:`FACE_BASES` (forward, right, up). Pixel
``(u, v)`` of a face looks along ``forward + x right + y up`` with
``x = (2u + 1) / res - 1`` and ``y = (2v + 1) / res - 1``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robodress.cloth.raster import FACE_BASES, Hits, pixel_centres, rasterise

__all__ = [
    "FACE_BASES",
    "CubeMap",
    "GoalPick",
    "pick_goal",
    "pixel_direction",
    "pixel_directions",
    "render_cubemap",
]


@dataclass(frozen=True)
class GoalPick:
    """The visible cloth point with the smallest value.

    Attributes:
        direction: Unit world direction from the effector to the point (with a tie
            tolerance, to the near-ties' mean: see :func:`pick_goal`). Shape (3,).
        point: The point on the cloth, world frame [m]. Shape (3,).
        value: Its interpolated value (the geodesic distance [m]).
        face: Cube face index 0..5 (see :data:`FACE_BASES`).
        pixel: (u, v) pixel on that face.
        triangle: Index of the triangle hit in the rendered faces (for the two-layer
            mesh, ``two_layer.face_layer[triangle]`` tells inner, outer or rim).
    """

    direction: NDArray[np.float64]
    point: NDArray[np.float64]
    value: float
    face: int
    pixel: tuple[int, int]
    triangle: int = -1


@dataclass(frozen=True)
class CubeMap:
    """A rendered cube map.

    Attributes:
        value: Interpolated value of the first surface hit, +inf where nothing (or an
            occluder) is hit. Shape (6, res, res), indexed [face, v, u].
        depth: Distance along the unit pixel ray to the hit [m], +inf if none. Same shape.
        triangle: Index of the triangle hit (occluders follow the mesh's faces), -1 if
            none. Same shape.
        eye: Effector position, world [m]. Shape (3,).
        rotation: R_world_eff. Shape (3, 3).
    """

    value: NDArray[np.float64]
    depth: NDArray[np.float64]
    triangle: NDArray[np.int64]
    eye: NDArray[np.float64]
    rotation: NDArray[np.float64]

    @property
    def res(self) -> int:
        """Pixels per face side."""
        return self.value.shape[1]

    def pick(self) -> GoalPick | None:
        """The pixel of smallest finite value (first in face, v, u order on ties).

        Returns:
            The pick, or None if no cloth is visible.
        """
        flat = int(np.argmin(self.value))
        value = float(self.value.flat[flat])
        if not np.isfinite(value):
            return None
        face, v, u = (int(i) for i in np.unravel_index(flat, self.value.shape))
        direction = pixel_direction(self.rotation, self.res, face, u, v)
        point = self.eye + float(self.depth[face, v, u]) * direction
        return GoalPick(direction, point, value, face, (u, v), int(self.triangle[face, v, u]))


def pixel_direction(
    rotation: ArrayLike, res: int, face: int, u: int, v: int
) -> NDArray[np.float64]:
    """Unit world direction of one pixel centre. Shape (3,)."""
    x, y = (2.0 * u + 1.0) / res - 1.0, (2.0 * v + 1.0) / res - 1.0
    d = FACE_BASES[face, 0] + x * FACE_BASES[face, 1] + y * FACE_BASES[face, 2]
    return np.asarray(rotation, dtype=np.float64) @ (d / np.linalg.norm(d))


def pixel_directions(rotation: ArrayLike, res: int) -> NDArray[np.float64]:
    """Unit world directions of every pixel centre. Shape (6, res, res, 3), [face, v, u].

    Args:
        rotation: R_world_eff. Shape (3, 3).
        res: Pixels per face side.
    """
    x, y = np.meshgrid(
        pixel_centres(res), pixel_centres(res)
    )  # x varies along u (columns), y along v (rows)
    d = (
        FACE_BASES[:, None, None, 0]
        + x[None, :, :, None] * FACE_BASES[:, None, None, 1]
        + y[None, :, :, None] * FACE_BASES[:, None, None, 2]
    )
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d @ np.asarray(rotation, dtype=np.float64).T


def render_cubemap(
    positions: ArrayLike,
    faces: ArrayLike,
    values: ArrayLike,
    eye: ArrayLike,
    rotation: ArrayLike,
    res: int = 32,
    occluders: ArrayLike | None = None,
    cull_back_faces: bool = True,
) -> CubeMap:
    """Render per-vertex values of the visible surface into a cube map around ``eye``.

    Args:
        positions: Vertex positions, world [m]. Shape (n, 3).
        faces: Triangles. Shape (m, 3).
        values: Per-vertex value (geodesic distance [m]); non-finite values count as
            unreachable (+inf) but still occlude. Shape (n,).
        eye: Effector position, world [m]. Shape (3,).
        rotation: R_world_eff, columns are the effector axes in world. Shape (3, 3).
        res: Pixels per face side.
        occluders: Extra triangles that hide the cloth and have value +inf (body
            parts), world [m], double-sided. Shape (k, 3, 3).
        cull_back_faces: Skip triangles facing away from the eye. Exact for a closed,
            consistently oriented surface seen from outside it (the two-layer mesh,
            whose faces point out of the cloth's thickness); set False otherwise.

    Returns:
        The rendered :class:`CubeMap`.
    """
    hits, eye, rot = _render(
        positions, faces, values, eye, rotation, res, occluders, cull_back_faces
    )
    return _assemble(hits, eye, rot, res)


def pick_goal(
    positions: ArrayLike,
    faces: ArrayLike,
    values: ArrayLike,
    eye: ArrayLike,
    rotation: ArrayLike,
    res: int = 32,
    occluders: ArrayLike | None = None,
    cull_back_faces: bool = True,
    tie_tolerance: float = 0.0,
) -> GoalPick | None:
    """The visible point of smallest value, as :func:`render_cubemap` then :meth:`CubeMap.pick`.

    Skips building the images.

    Args:
        positions: Vertex positions, world [m]. Shape (n, 3).
        faces: Triangles. Shape (m, 3).
        values: Per-vertex value (geodesic distance [m]). Shape (n,).
        eye: Effector position, world [m]. Shape (3,).
        rotation: R_world_eff. Shape (3, 3).
        res: Pixels per face side.
        occluders: Extra opaque triangles, world [m]. Shape (k, 3, 3).
        cull_back_faces: As in :func:`render_cubemap`.
        tie_tolerance: With ``> 0``, the direction is the mean of the directions of every
            pixel whose value is within this much of the smallest [m] (the point, value
            and pixel stay the best pixel's). When the target ring itself is in view,
            all of its pixels have a distance near zero and the single smallest one is
            any point of the ring, from tick to tick: the mean of the near-ties points
            into the ring instead of at one of its edges. 0 is the seed's rule.

    Returns:
        The pick, or None if no cloth is visible.
    """
    hits, eye, rot = _render(
        positions, faces, values, eye, rotation, res, occluders, cull_back_faces
    )
    if len(hits.value) == 0:
        return None
    best = int(np.argmin(hits.value))  # hits are in pixel order: ties go to the first pixel
    value = float(hits.value[best])
    if not np.isfinite(value):
        return None
    pixel = int(hits.pixel[best])
    face, v, u = pixel // (res * res), (pixel // res) % res, pixel % res
    direction = pixel_direction(rot, res, face, u, v)
    depth = float(hits.t[best]) * float(_ray_lengths(res)[pixel])
    tri = int(hits.tri[best])
    point = eye + depth * direction
    if tie_tolerance > 0:
        near = hits.pixel[hits.value <= value + tie_tolerance]
        if len(near) > 1:
            mean = _local_directions(res)[near].sum(axis=0) @ rot.T
            norm = float(np.linalg.norm(mean))
            if norm > 1e-6 * len(near):  # ties all around the eye cancel: keep the best
                direction = mean / norm
    return GoalPick(direction, point, value, face, (u, v), tri)


@lru_cache(maxsize=8)
def _local_directions(res: int) -> NDArray[np.float64]:
    """Unit pixel directions in the effector frame, flat pixel order. Shape (6 res^2, 3)."""
    out = pixel_directions(np.eye(3), res).reshape(-1, 3)
    out.setflags(write=False)
    return out


def _render(
    positions: ArrayLike,
    faces: ArrayLike,
    values: ArrayLike,
    eye: ArrayLike,
    rotation: ArrayLike,
    res: int,
    occluders: ArrayLike | None,
    cull_back_faces: bool,
) -> tuple[Hits, NDArray[np.float64], NDArray[np.float64]]:
    p = np.asarray(positions, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    vals = np.asarray(values, dtype=np.float64)
    eye = np.asarray(eye, dtype=np.float64).reshape(3)
    rot = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    n_mesh = len(f)
    flag = None
    if occluders is not None and len(occ := np.asarray(occluders, dtype=np.float64)):
        occ = occ.reshape(-1, 3, 3)
        base = len(p)
        p = np.concatenate([p, occ.reshape(-1, 3)])
        vals = np.concatenate([vals, np.zeros(occ.shape[0] * 3)])
        f = np.concatenate([f, base + np.arange(occ.shape[0] * 3).reshape(-1, 3)])
        flag = np.arange(len(f)) >= n_mesh
    return rasterise(p, f, vals, eye, rot, res, cull_back_faces, flag), eye, rot


def _assemble(hits: Hits, eye: NDArray[np.float64], rot: NDArray[np.float64], res: int) -> CubeMap:
    size = 6 * res * res
    out_v = np.full(size, np.inf)
    out_d = np.full(size, np.inf)
    out_t = np.full(size, -1, dtype=np.int64)
    out_v[hits.pixel] = hits.value
    out_d[hits.pixel] = hits.t * (_ray_lengths(res)).take(hits.pixel)
    out_t[hits.pixel] = hits.tri
    shape = (6, res, res)
    return CubeMap(out_v.reshape(shape), out_d.reshape(shape), out_t.reshape(shape), eye, rot)


@lru_cache(maxsize=8)
def _ray_lengths(res: int) -> NDArray[np.float64]:
    """Length of each pixel's ray forward + x right + y up, flat pixel order."""
    c = pixel_centres(res)
    return np.tile(np.sqrt(1.0 + c[None, :] ** 2 + c[:, None] ** 2).reshape(-1), 6)
