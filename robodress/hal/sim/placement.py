"""Where the garment starts: a pose that puts a grip arc on a clamp's pad (pure math).

A clamp holds a rim by an arc of it: the arc's middle sits at the pad's centre and
its chord runs along the pad (a 120-degree arc of a 6 cm rim has a 10.4 cm chord on
the 12 cm pad); the arc keeps its rest curvature, as in the measured working setting.
Frames: ``R_world_garment`` maps the
garment's own frame (armhole at the origin, sleeve along local -z) to the world;
points on the pad are given in the gripper body's frame.
"""

from __future__ import annotations

import numpy as np

from robodress.errors import ConfigError

FloatArray = np.ndarray


def _unit(v: FloatArray, what: str) -> FloatArray:
    v = np.asarray(v, dtype=float).reshape(3)
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        raise ConfigError(None, what, "must be a non-zero vector")
    return v / n


def rotation_about(axis: FloatArray, angle: float) -> FloatArray:
    """Rotation matrix about a unit ``axis`` by ``angle`` [rad]. Shape (3, 3)."""
    a = _unit(axis, "axis")
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def garment_rotation(
    center_dir_local: FloatArray, up_world: FloatArray, normal_world: FloatArray
) -> FloatArray:
    """The garment's orientation from where its grip arc and its opening point.

    It maps the arc's middle direction to ``up_world`` and the garment's local +z (out
    of the armhole) to ``normal_world``.

    Args:
        center_dir_local: Arc middle direction in the garment frame, perpendicular to z.
        up_world: Where that direction points in the world. Shape (3,).
        normal_world: Where the armhole's outward normal points; made perpendicular to
            ``up_world``. Shape (3,).

    Returns:
        R_world_garment, shape (3, 3).
    """
    c = _unit(center_dir_local, "center_dir")
    z = np.array([0.0, 0.0, 1.0])
    c = _unit(c - z * (c @ z), "center_dir (perpendicular to the sleeve axis)")
    up = _unit(up_world, "up_world")
    n = _unit(normal_world - up * (np.asarray(normal_world, float) @ up), "normal_world")
    local = np.stack([c, np.cross(z, c), z], axis=1)
    world = np.stack([up, np.cross(n, up), n], axis=1)
    return world @ local.T


def pad_pose_frame(
    pad_axis_world: FloatArray, toward_world: FloatArray, tilt: float
) -> tuple[FloatArray, FloatArray]:
    """Up and opening-normal directions for a rim hanging from a horizontal pad.

    Args:
        pad_axis_world: Direction of the pad (the rim's tangent at the arc middle).
        toward_world: Roughly where the opening should face (made horizontal, across
            the pad).
        tilt: How far the sleeve axis points below horizontal [rad] (rotation about the pad).

    Returns:
        (up_world, normal_world), each shape (3,).
    """
    u = _unit(pad_axis_world, "pad axis")
    t = np.asarray(toward_world, dtype=float)
    n = t - u * (t @ u)
    n[2] = 0.0
    n = _unit(n, "opening direction (horizontal, across the pad)")
    up = _unit(np.cross(u, n), "up")
    if up[2] < 0:
        up = -up
    # Rotating about n x up by +tilt turns n toward up: the sleeve's far end (-n) dips.
    rot = rotation_about(np.cross(n, up), tilt)
    return rot @ up, rot @ n


def pad_plane_frame(
    pad_axis_world: FloatArray, tip_world: FloatArray, tilt: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Up and opening-normal directions for a rim held in the pad's face plane.

    The arc curves within the plane of the pad and the clamp's tip axis (as a flat pad
    pinches it), so the opening lies beyond the pad along the tip; of the two sides of
    that plane the opening faces the upper one.

    Args:
        pad_axis_world: Direction of the pad. Shape (3,).
        tip_world: The clamp's centre-to-tip direction. Shape (3,).
        tilt: Extra rotation of the rim about the pad axis [rad] (right-handed).

    Returns:
        (up_world, normal_world): from the rim's centre to the arc middle, and the
        opening's outward normal; each shape (3,).
    """
    u = _unit(pad_axis_world, "pad axis")
    t = np.asarray(tip_world, dtype=float)
    up = -_unit(t - u * (t @ u), "tip (across the pad)")
    n = np.cross(u, up)
    if n[2] < 0:
        n = -n
    rot = rotation_about(u, tilt)
    return rot @ up, rot @ n


def quat_from_matrix(R: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z) of a rotation matrix. Shape (4,)."""
    R = np.asarray(R, dtype=float)
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0
    y = np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0
    z = np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)
