"""Which mesh vertices a depth camera sees.

Two questions, one projection:

- :func:`project` (the estimator's): is a vertex in the image and not hidden behind
  something the camera measured nearer? Used to pick the vertices that may take data
  terms from the cloud.
- :func:`visible_vertices` (the benchmark's ground truth): does a vertex lie on the
  surface the noiseless rendered depth shows, within a tolerance?

Pure numpy. Conventions as :mod:`robodress.perception.camera` (optical z depth, pixel
centres at integer (u, v)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraView:
    """A camera and what it measured, for occlusion tests.

    Attributes:
        K: Intrinsics, shape (3, 3).
        T_world_camera: Optical-frame pose, shape (4, 4).
        depth: Measured depth of everything in view (cloth, robot, body) [m], shape
            (h, w), 0 = no measurement.
        cloth: Which pixels hold cloth points (after segmentation), shape (h, w) bool,
            or None when unknown (every measured pixel may be cloth).
        empty: Pixels where the camera saw nothing at all (not a hole in a surface),
            shape (h, w) bool, or None to take every pixel without depth as empty.
    """

    K: np.ndarray
    T_world_camera: np.ndarray
    depth: np.ndarray
    cloth: np.ndarray | None = None
    empty: np.ndarray | None = None

    @property
    def width(self) -> int:
        """Image width [px]."""
        return int(self.depth.shape[1])

    @property
    def height(self) -> int:
        """Image height [px]."""
        return int(self.depth.shape[0])


def to_pixels(
    points_world: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project world points: (u (n,), v (n,)) [px] and optical depth z (n,) [m]."""
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    cam = (np.asarray(points_world, dtype=float) - t) @ R
    z = cam[:, 2]
    zs = np.where(z > 1e-9, z, np.nan)
    u = K[0, 0] * cam[:, 0] / zs + K[0, 2]
    v = K[1, 1] * cam[:, 1] / zs + K[1, 2]
    return u, v, z


def _in_image(u: np.ndarray, v: np.ndarray, width: int, height: int) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return (u > -0.5) & (u < width - 0.5) & (v > -0.5) & (v < height - 0.5)


def project(
    vertices: np.ndarray, view: CameraView, occlusion_tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Classify vertices by what the camera measured at their pixels.

    Args:
        vertices: World positions [m], shape (n, 3).
        view: The camera and its measured depth.
        occlusion_tol: Depth tolerance [m]: hidden when the measurement is nearer by
            more than this, seen through when it is farther by more than this.

    Returns:
        visible: In the image and not hidden behind a nearer measurement (a pixel with
            no measurement counts as visible), shape (n,) bool.
        on_cloth: Visible and its pixel holds a cloth point (any measurement when
            ``view.cloth`` is None), shape (n,) bool.
        free: Visible where the camera saw nothing (``view.empty``) or saw farther:
            nothing can be there (free space), shape (n,) bool.
    """
    n = len(vertices)
    visible, on_cloth, free = (np.zeros(n, dtype=bool) for _ in range(3))
    u, v, z = to_pixels(vertices, view.K, view.T_world_camera)
    idx = np.flatnonzero(_in_image(u, v, view.width, view.height) & (z > 0))
    if len(idx) == 0:
        return visible, on_cloth, free
    ui = np.rint(u[idx]).astype(np.int64)
    vi = np.rint(v[idx]).astype(np.int64)
    zm = view.depth[vi, ui]
    zi = z[idx]
    measured = zm > 0
    seen = ~(measured & (zm < zi - occlusion_tol))
    visible[idx] = seen
    cloth = view.cloth[vi, ui] if view.cloth is not None else measured
    on_cloth[idx] = seen & cloth
    nothing = view.empty[vi, ui] if view.empty is not None else ~measured
    free[idx] = nothing | (measured & (zm > zi + occlusion_tol))
    return visible, on_cloth, free


def visible_vertices(
    vertices: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    depth_true: np.ndarray,
    tol: float,
) -> np.ndarray:
    """Vertices the camera sees, by a noiseless rendered depth (the twin's ground truth).

    A vertex is visible when it projects inside the image and its optical depth matches
    the rendered depth within ``tol`` at one of the four pixels around its projection
    (so vertices on a silhouette are not lost to rounding).

    Args:
        vertices: World positions [m], shape (n, 3).
        K: Intrinsics, shape (3, 3).
        T_world_camera: Optical-frame pose, shape (4, 4).
        depth_true: Noiseless depth of the whole scene [m], shape (h, w), 0 = nothing.
        tol: Depth agreement [m] (about the mesh's edge length).

    Returns:
        Shape (n,) bool.
    """
    h, w = depth_true.shape
    u, v, z = to_pixels(vertices, K, T_world_camera)
    inside = _in_image(u, v, w, h) & (z > 0)
    out = np.zeros(len(z), dtype=bool)
    idx = np.flatnonzero(inside)
    if len(idx) == 0:
        return out
    u0 = np.floor(u[idx]).astype(np.int64)
    v0 = np.floor(v[idx]).astype(np.int64)
    zi = z[idx]
    match = np.zeros(len(idx), dtype=bool)
    for du in (0, 1):
        for dv in (0, 1):
            uu = np.clip(u0 + du, 0, w - 1)
            vv = np.clip(v0 + dv, 0, h - 1)
            zt = depth_true[vv, uu]
            match |= (zt > 0) & (np.abs(zt - zi) < tol)
    out[idx] = match
    return out


def empty_pixels(depth: np.ndarray, hole_px: int) -> np.ndarray:
    """Pixels without depth farther than ``hole_px`` from any pixel with depth.

    Stereo depth has holes a few pixels wide at edges and on grazing surfaces; a
    pixel that far from every measurement saw nothing (the view is empty there).

    Args:
        depth: Depth [m], shape (h, w), 0 = none.
        hole_px: Widest hole [px] that still counts as a hole.

    Returns:
        Shape (h, w) bool.
    """
    valid = depth > 0
    grown = valid.copy()
    for _ in range(hole_px):
        step = grown.copy()
        step[1:] |= grown[:-1]
        step[:-1] |= grown[1:]
        step[:, 1:] |= grown[:, :-1]
        step[:, :-1] |= grown[:, 1:]
        grown = step
    return ~grown
