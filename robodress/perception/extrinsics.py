"""The camera-to-rig transform from a marker held by a gripper (robot-world / hand-eye).

At pose ``i`` the forward kinematics give the gripper body's pose ``A_i = T_world_gripper``
and the camera sees the marker at ``B_i = T_camera_marker``. With the two unknowns
``X = T_world_camera`` (the camera is fixed) and ``Y = T_gripper_marker`` (the marker is
fixed on the gripper), every pose gives ``A_i Y = X B_i``: the marker's pose in the world
through the arm equals the one through the camera.

:func:`solve_marker_extrinsics` solves it in three steps: the rotations from the null
space of the stacked linear equations ``R_Ai R_Y = R_X R_Bi`` (Kronecker form), the
translations by linear least squares, then a nonlinear least-squares refinement of both
poses on the marker-pose discrepancy (translation [m] plus rotation [rad] times
``rot_weight_m``). With ``K`` and the marker's detected image points it then refines on
the reprojection error instead (what the camera really measures). The result carries the
residual of every pose. Poses that cannot determine the answer (too few, all the same
rotation, rotations about one axis only) raise :class:`DegeneratePosesError`.

Pure numpy / scipy: no camera, no OpenCV.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from robodress.errors import ConfigError

#: Fewest poses accepted (three determine the answer; use six or more in practice).
MIN_POSES = 3


class DegeneratePosesError(ConfigError):
    """The calibration poses cannot determine the camera's pose (the message says why)."""

    def __init__(self, message: str) -> None:
        super().__init__(None, "poses", message)


@dataclass(frozen=True)
class MarkerObservations:
    """What the camera measured at each pose, for the reprojection refinement.

    Attributes:
        K: Camera intrinsics, shape (3, 3).
        object_points: The marker's points in its own frame [m], shape (m, 3).
        image_points: Their detected pixels (u, v) per pose, shape (n, m, 2).
    """

    K: np.ndarray
    object_points: np.ndarray
    image_points: np.ndarray


@dataclass(frozen=True)
class ExtrinsicsResult:
    """The solved transforms and how well each pose agrees with them.

    Attributes:
        T_world_camera: Pose of the camera's optical frame in the world, shape (4, 4).
        T_gripper_marker: Pose of the marker in the gripper body's frame, shape (4, 4).
        residual_mm: Per pose, distance between the marker's position through the arm
            and through the camera [mm], shape (n,).
        residual_deg: Per pose, angle between the two marker orientations [deg], shape (n,).
        reprojection_px: Per pose, RMS reprojection error of the marker points [px],
            shape (n,), or None without observations.
    """

    T_world_camera: np.ndarray
    T_gripper_marker: np.ndarray
    residual_mm: np.ndarray
    residual_deg: np.ndarray
    reprojection_px: np.ndarray | None = None


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The 4 x 4 transform of rotation ``R`` (3, 3) and translation ``t`` (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, float).reshape(3)
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms, shape (..., 4, 4)."""
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation [m] and rotation [deg] between transforms, shapes (...,) each."""
    dt = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    Rd = np.einsum("...ji,...jk->...ik", T_a[..., :3, :3], T_b[..., :3, :3])
    angle = Rotation.from_matrix(Rd.reshape(-1, 3, 3)).magnitude().reshape(Rd.shape[:-2])
    return dt, np.degrees(angle)


def _as_stack(name: str, T: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
    arr = np.asarray(T, dtype=float)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4) or not np.all(np.isfinite(arr)):
        raise ConfigError(None, name, f"must be finite (n, 4, 4) transforms, got {arr.shape}")
    R = arr[:, :3, :3]
    if not np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-5):
        raise ConfigError(None, name, "rotation parts must be orthonormal")
    return arr


def check_poses(T_world_gripper: np.ndarray, min_rotation_deg: float = 5.0) -> None:
    """Raise :class:`DegeneratePosesError` unless the poses can determine the answer.

    The gripper must turn by at least ``min_rotation_deg`` about two different axes
    across the poses (relative to the first pose); with rotations about one axis only,
    the marker's offset along that axis cannot be told apart from the camera's.
    """
    n = len(T_world_gripper)
    if n < MIN_POSES:
        raise DegeneratePosesError(f"{n} poses given, at least {MIN_POSES} are needed (use 6+)")
    R = T_world_gripper[:, :3, :3]
    rel = np.einsum("ji,njk->nik", R[0], R[1:])
    omega = Rotation.from_matrix(rel).as_rotvec()
    lim = np.radians(min_rotation_deg)
    biggest = float(np.max(np.linalg.norm(omega, axis=1)))
    if biggest < lim:
        raise DegeneratePosesError(
            f"the gripper has the same orientation in every pose (it turns at most "
            f"{np.degrees(biggest):.1f} deg, at least {min_rotation_deg:g} needed): "
            "turn the wrist between poses"
        )
    s = np.linalg.svd(omega, compute_uv=False)
    if len(s) < 2 or s[1] < lim:
        raise DegeneratePosesError(
            "the gripper turns about one axis only across the poses: add poses turned "
            f"about another axis (by {min_rotation_deg:g} deg or more)"
        )


def _project_rotation(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def linear_solution(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form ``(X, Y)`` of ``A_i Y = X B_i`` (rotations, then translations)."""
    n = len(A)
    eye = np.eye(3)
    rows = [
        np.hstack([np.kron(eye, A[i, :3, :3]), -np.kron(B[i, :3, :3].T, eye)]) for i in range(n)
    ]
    _, _, Vt = np.linalg.svd(np.vstack(rows))
    v = Vt[-1]
    RY, RX = v[:9].reshape(3, 3, order="F"), v[9:].reshape(3, 3, order="F")
    if np.linalg.det(RX) < 0:
        RX, RY = -RX, -RY
    RX, RY = _project_rotation(RX), _project_rotation(RY)
    # R_Ai t_Y - t_X = R_X t_Bi - t_Ai
    lhs = np.vstack([np.hstack([A[i, :3, :3], -eye]) for i in range(n)])
    rhs = np.concatenate([RX @ B[i, :3, 3] - A[i, :3, 3] for i in range(n)])
    t = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return make_transform(RX, t[3:]), make_transform(RY, t[:3])


def _unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    X = make_transform(Rotation.from_rotvec(x[0:3]).as_matrix(), x[3:6])
    Y = make_transform(Rotation.from_rotvec(x[6:9]).as_matrix(), x[9:12])
    return X, Y


def _pack(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    rx = Rotation.from_matrix(X[:3, :3]).as_rotvec()
    ry = Rotation.from_matrix(Y[:3, :3]).as_rotvec()
    return np.concatenate([rx, X[:3, 3], ry, Y[:3, 3]])


def _pose_residuals(x: np.ndarray, A: np.ndarray, B: np.ndarray, w: float) -> np.ndarray:
    X, Y = _unpack(x)
    via_arm, via_cam = A @ Y, X @ B
    dp = via_arm[:, :3, 3] - via_cam[:, :3, 3]
    Rd = np.einsum("nji,njk->nik", via_cam[:, :3, :3], via_arm[:, :3, :3])
    dr = Rotation.from_matrix(Rd).as_rotvec()
    return np.concatenate([dp, w * dr], axis=1).ravel()


def project(K: np.ndarray, T_camera_points: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Pixels (u, v) of ``points`` (m, 3) seen through poses (n, 4, 4). Shape (n, m, 2)."""
    p = (
        np.einsum("nij,mj->nmi", T_camera_points[:, :3, :3], points)
        + T_camera_points[:, None, :3, 3]
    )
    z = p[..., 2:3]
    uv1 = np.einsum("ij,nmj->nmi", K, p / np.where(np.abs(z) > 1e-9, z, 1e-9))
    return uv1[..., :2]


def _reprojection_residuals(x: np.ndarray, A: np.ndarray, obs: MarkerObservations) -> np.ndarray:
    X, Y = _unpack(x)
    T_cam_marker = invert(X)[None] @ A @ Y[None]
    return (project(obs.K, T_cam_marker, obs.object_points) - obs.image_points).ravel()


def solve_marker_extrinsics(
    T_world_gripper: Sequence[np.ndarray] | np.ndarray,
    T_camera_marker: Sequence[np.ndarray] | np.ndarray,
    observations: MarkerObservations | None = None,
    rot_weight_m: float = 0.5,
    min_rotation_deg: float = 5.0,
) -> ExtrinsicsResult:
    """Solve ``T_world_camera`` and ``T_gripper_marker`` from n poses.

    Args:
        T_world_gripper: Gripper body poses from the forward kinematics, shape (n, 4, 4).
        T_camera_marker: Marker poses the camera measured (e.g. PnP), shape (n, 4, 4).
        observations: The detected marker points, for a final reprojection refinement.
        rot_weight_m: Weight of a rotation discrepancy [m per rad] against a translation
            one in the pose refinement (the ratio of the two noises).
        min_rotation_deg: See :func:`check_poses`.

    Raises:
        ConfigError: Malformed transforms, or poses and observations of different counts.
        DegeneratePosesError: Too few poses, or their rotations do not span two axes.
    """
    A = _as_stack("T_world_gripper", T_world_gripper)
    B = _as_stack("T_camera_marker", T_camera_marker)
    if len(A) != len(B):
        raise ConfigError(None, "poses", f"{len(A)} gripper poses but {len(B)} marker poses")
    check_poses(A, min_rotation_deg)
    X, Y = linear_solution(A, B)
    fit = least_squares(_pose_residuals, _pack(X, Y), args=(A, B, rot_weight_m), method="lm")
    X, Y = _unpack(fit.x)
    reproj = None
    if observations is not None:
        img = np.asarray(observations.image_points, float)
        if img.shape[0] != len(A) or img.shape[1:] != (len(observations.object_points), 2):
            raise ConfigError(
                None, "observations", f"image points {img.shape} do not match {len(A)} poses"
            )
        obs = MarkerObservations(
            np.asarray(observations.K, float), np.asarray(observations.object_points, float), img
        )
        fit = least_squares(_reprojection_residuals, fit.x, args=(A, obs), method="lm")
        X, Y = _unpack(fit.x)
        r = _reprojection_residuals(fit.x, A, obs).reshape(len(A), -1, 2)
        reproj = np.sqrt(np.mean(np.sum(r**2, axis=2), axis=1))
    dt, dr = pose_error(A @ Y, X @ B)
    return ExtrinsicsResult(X, Y, 1000.0 * dt, dr, reproj)
