"""Depth frames to world point clouds: validation, back-projection, voxel downsampling.

Pure numpy. A frame that cannot be used (no valid depth, wrong size, a non-finite pose
or intrinsics) is rejected by :func:`check_frame` with a reason, so the caller can hold
its last estimate and say why.
"""

from __future__ import annotations

import numpy as np

from robodress.perception.camera import DepthFrame

#: A frame needs at least this many valid pixels to be used.
MIN_VALID_PIXELS = 1


def check_frame(
    frame: DepthFrame,
    expected_shape: tuple[int, int] | None = None,
    min_valid: int = MIN_VALID_PIXELS,
) -> str | None:
    """Why ``frame`` cannot be used, or None when it can.

    Args:
        frame: The depth frame.
        expected_shape: (height, width) [px] the camera is configured for, or None.
        min_valid: Fewest pixels with a finite, positive depth.

    Returns:
        A one-line reason ("wrong size 120x160, expected 240x320", "no valid depth",
        "non-finite camera pose", ...), or None for a good frame.
    """
    h, w = frame.shape
    if expected_shape is not None and (h, w) != tuple(expected_shape):
        eh, ew = expected_shape
        return f"wrong size {w}x{h} px, expected {ew}x{eh} px"
    if h == 0 or w == 0:
        return "empty depth image"
    T = np.asarray(frame.T_world_camera, dtype=float)
    if not np.all(np.isfinite(T)):
        return "non-finite camera pose"
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
        return "camera pose is not a rotation"
    K = np.asarray(frame.K, dtype=float)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        return "bad intrinsics (non-finite or non-positive focal length)"
    if not np.isfinite(frame.stamp):
        return "non-finite stamp"
    z = frame.depth
    if z.dtype == np.uint16:
        n_valid = int(np.count_nonzero(z))
    else:
        n_valid = int(np.count_nonzero(np.isfinite(z) & (z > 0)))
    if n_valid < min_valid:
        return f"no valid depth ({n_valid} valid pixels, need {min_valid})"
    return None


def frame_cloud(
    frame: DepthFrame, stride: int = 1, max_depth: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Valid pixels of a frame as world points, with their flat pixel indices.

    Args:
        frame: The depth frame (float metres or uint16 millimetres).
        stride: Keep every ``stride``-th row and column (1 = all pixels).
        max_depth: Drop depths beyond this [m] (None = keep all).

    Returns:
        points: World points [m], shape (k, 3).
        pixels: Flat index ``v * width + u`` of each point in the full image, shape (k,).
    """
    h, w = frame.shape
    z = frame.depth_m()
    if stride > 1:
        z = z[::stride, ::stride]
    valid = np.isfinite(z) & (z > 0)
    if max_depth is not None:
        valid &= z <= max_depth
    vs, us = np.nonzero(valid)
    zz = z[vs, us]
    vs = vs * stride
    us = us * stride
    K = frame.K
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    cam = np.empty((len(zz), 3))
    cam[:, 0] = (us - cx) * (zz / fx)
    cam[:, 1] = (vs - cy) * (zz / fy)
    cam[:, 2] = zz
    T = frame.T_world_camera
    points = cam @ T[:3, :3].T + T[:3, 3]
    return points, vs * w + us


def frame_points(frame: DepthFrame, stride: int = 1, max_depth: float | None = None) -> np.ndarray:
    """Valid pixels of a frame as world points [m]. Shape (k, 3).

    See :func:`frame_cloud` (which also gives each point's pixel).
    """
    return frame_cloud(frame, stride, max_depth)[0]


def voxel_downsample(points: np.ndarray, size: float) -> np.ndarray:
    """One point per occupied voxel (the mean of the voxel's points).

    Args:
        points: Points [m], shape (k, 3).
        size: Voxel edge [m], > 0.

    Returns:
        The voxel means [m], shape (j, 3), j <= k, in order of first occurrence.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0 or size <= 0:
        return points.copy()
    keys = np.floor(points / size).astype(np.int64)
    _, first, inverse, counts = np.unique(
        keys, axis=0, return_index=True, return_inverse=True, return_counts=True
    )
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, points)
    means = sums / counts[:, None]
    return means[np.argsort(first)]
