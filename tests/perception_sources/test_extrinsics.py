"""The robot-world / hand-eye math: a known camera and marker pose recovered from noisy poses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robodress.errors import ConfigError
from robodress.perception.camera import intrinsics_from_fovy
from robodress.perception.extrinsics import (
    DegeneratePosesError,
    MarkerObservations,
    invert,
    linear_solution,
    make_transform,
    pose_error,
    project,
    solve_marker_extrinsics,
)

# a camera 1.6 m in front of the torso looking back at it (as in the reference hw_config)
X_TRUE = np.array([[0, 0, -1, 1.6], [1, 0, 0, 0], [0, -1, 0, 1.2], [0, 0, 0, 1]], float)
Y_TRUE = make_transform(Rotation.from_euler("xyz", [5, -80, 10], degrees=True).as_matrix(),
                        [0.02, -0.01, -0.07])
MARKER = 0.03 * np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]], float)


def gripper_poses(rng: np.random.Generator, n: int, spread_deg: float = 25.0) -> np.ndarray:
    """Gripper poses around (0.4, -0.1, 1.1) whose marker faces the camera, turned randomly."""
    base = X_TRUE @ make_transform(Rotation.from_euler("x", 180, degrees=True).as_matrix(),
                                   [0, 0, 1.2]) @ invert(Y_TRUE)
    out = []
    for _ in range(n):
        R = Rotation.from_rotvec(np.radians(spread_deg) * rng.uniform(-1, 1, 3)).as_matrix()
        T = base.copy()
        T[:3, :3] = R @ base[:3, :3]
        T[:3, 3] += rng.uniform(-0.1, 0.1, 3)
        out.append(T)
    return np.array(out)


def perturb(T: np.ndarray, rng: np.random.Generator, mm: float, deg: float) -> np.ndarray:
    out = T.copy()
    for i in range(len(T)):
        dR = Rotation.from_rotvec(np.radians(deg) * rng.standard_normal(3)).as_matrix()
        out[i, :3, :3] = dR @ T[i, :3, :3]
        out[i, :3, 3] += 1e-3 * mm * rng.standard_normal(3)
    return out


def test_exact_poses_give_the_exact_answer():
    rng = np.random.default_rng(0)
    A = gripper_poses(rng, 6)
    B = invert(X_TRUE)[None] @ A @ Y_TRUE[None]
    X, Y = linear_solution(A, B)
    assert np.allclose(X, X_TRUE, atol=1e-9) and np.allclose(Y, Y_TRUE, atol=1e-9)
    res = solve_marker_extrinsics(A, B)
    assert np.allclose(res.T_world_camera, X_TRUE, atol=1e-9)
    assert np.all(res.residual_mm < 1e-6) and np.all(res.residual_deg < 1e-6)


def test_noisy_poses_recover_the_camera():
    rng = np.random.default_rng(1)
    A = gripper_poses(rng, 12)
    # 1 mm and 0.1 deg per axis: 0.1 deg at 1.2 m is 2 mm of the camera's position per pose
    B = perturb(invert(X_TRUE)[None] @ A @ Y_TRUE[None], rng, mm=1.0, deg=0.1)
    res = solve_marker_extrinsics(A, B)
    dt, dr = pose_error(res.T_world_camera, X_TRUE)
    assert dt < 0.005 and dr < 0.3
    dt, dr = pose_error(res.T_gripper_marker, Y_TRUE)
    assert dt < 0.005 and dr < 0.3
    assert res.residual_mm.shape == (12,)
    assert 0.3 < np.median(res.residual_mm) < 4.0  # the noise shows in the residuals
    # a gross error in one pose stands out in its residual
    B[3, :3, 3] += [0.05, 0, 0]
    bad = solve_marker_extrinsics(A, B)
    assert int(np.argmax(bad.residual_mm)) == 3


def test_reprojection_refinement_with_pixel_noise():
    K = intrinsics_from_fovy(1280, 800, 55.0)
    for seed in range(3):
        rng = np.random.default_rng(seed)
        A = gripper_poses(rng, 10)
        B_true = invert(X_TRUE)[None] @ A @ Y_TRUE[None]
        px = project(K, B_true, MARKER) + 0.3 * rng.standard_normal((10, 4, 2))
        assert np.all((px > 0) & (px < [1280, 800]))
        B = perturb(B_true, rng, mm=3.0, deg=1.0)  # a rough PnP
        res = solve_marker_extrinsics(A, B, MarkerObservations(K, MARKER, px))
        dt, dr = pose_error(res.T_world_camera, X_TRUE)
        assert dt < 0.006 and dr < 0.3  # a 6 cm marker 1.2 m away is about 38 px wide
        assert res.reprojection_px is not None and np.all(res.reprojection_px < 1.0)
        rough, _ = pose_error(solve_marker_extrinsics(A, B).T_world_camera, X_TRUE)
        assert dt <= rough + 1e-4


def opencv_solution(cv2, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # OpenCV's names for this set-up: its "world" is our camera, its "camera" our marker
    Bi, Ai = invert(B), invert(A)
    R_cw, t_cw, R_mg, t_mg = cv2.calibrateRobotWorldHandEye(
        list(Bi[:, :3, :3]), list(Bi[:, :3, 3:4]), list(Ai[:, :3, :3]), list(Ai[:, :3, 3:4])
    )
    return invert(make_transform(R_cw, t_cw.ravel())), invert(make_transform(R_mg, t_mg.ravel()))


def test_agrees_with_opencv_and_is_no_worse():
    cv2 = pytest.importorskip("cv2")
    for seed in range(3):
        rng = np.random.default_rng(seed)
        A = gripper_poses(rng, 10)
        B = invert(X_TRUE)[None] @ A @ Y_TRUE[None]
        X_cv, Y_cv = opencv_solution(cv2, A, B)
        res = solve_marker_extrinsics(A, B)
        assert np.allclose(res.T_world_camera, X_cv, atol=1e-9)
        assert np.allclose(res.T_gripper_marker, Y_cv, atol=1e-9)
        B = perturb(B, rng, mm=1.0, deg=0.2)
        X_cv, _ = opencv_solution(cv2, A, B)
        ours, theirs = (pose_error(X, X_TRUE)[0]
                        for X in (solve_marker_extrinsics(A, B).T_world_camera, X_cv))
        assert ours <= theirs


def test_too_few_or_degenerate_poses_are_refused():
    rng = np.random.default_rng(4)
    A = gripper_poses(rng, 6)
    B = invert(X_TRUE)[None] @ A @ Y_TRUE[None]
    with pytest.raises(DegeneratePosesError, match="at least 3"):
        solve_marker_extrinsics(A[:2], B[:2])
    same = A.copy()
    same[:, :3, :3] = A[0, :3, :3]
    with pytest.raises(DegeneratePosesError, match="same orientation"):
        solve_marker_extrinsics(same, invert(X_TRUE)[None] @ same @ Y_TRUE[None])
    one_axis = A.copy()
    for i, a in enumerate(np.linspace(0, 60, 6)):
        R = Rotation.from_euler("z", a, degrees=True).as_matrix()
        one_axis[i, :3, :3] = A[0, :3, :3] @ R
    with pytest.raises(DegeneratePosesError, match="one axis"):
        solve_marker_extrinsics(one_axis, invert(X_TRUE)[None] @ one_axis @ Y_TRUE[None])
    with pytest.raises(ConfigError, match="6 gripper poses but 5"):
        solve_marker_extrinsics(A, B[:5])
    bad = B.copy()
    bad[0, :3, :3] *= 2
    with pytest.raises(ConfigError, match="orthonormal"):
        solve_marker_extrinsics(A, bad)
