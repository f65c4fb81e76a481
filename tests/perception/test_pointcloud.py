"""Depth frames to points: back-projection, validation, voxel downsampling."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.perception.camera import DepthFrame
from robodress.perception.pointcloud import (
    check_frame,
    frame_cloud,
    frame_points,
    voxel_downsample,
)

from .conftest import HEIGHT, WIDTH, render


@pytest.fixture(scope="module")
def frame(camera, sleeve):
    K, T = camera
    return render(K, T, sleeve.vertices, sleeve.faces)


def test_points_match_the_frames_own_back_projection(frame):
    pts = frame_points(frame)
    assert len(pts) == np.count_nonzero(frame.depth) > 500
    assert np.allclose(pts, frame.points_world(), atol=1e-9)


def test_uint16_frames_give_the_same_points_to_a_millimetre(frame):
    mm = DepthFrame(frame.depth_mm(), frame.K, frame.T_world_camera, 0.0, "mm")
    a, b = frame_points(frame), frame_points(mm)
    assert a.shape == b.shape
    assert np.abs(a - b).max() < 2e-3


def test_pixels_index_the_points_in_the_image(frame):
    pts, pix = frame_cloud(frame)
    z = frame.depth_m().reshape(-1)
    assert np.all(z[pix] > 0)
    cam = (pts - frame.T_world_camera[:3, 3]) @ frame.T_world_camera[:3, :3]
    assert np.allclose(cam[:, 2], z[pix])


def test_stride_and_max_depth_thin_the_cloud(frame):
    full = frame_points(frame)
    strided, pix = frame_cloud(frame, stride=2)
    assert 0.15 * len(full) < len(strided) < 0.4 * len(full)
    v, u = np.divmod(pix, WIDTH)
    assert np.all(v % 2 == 0) and np.all(u % 2 == 0)
    near = frame_points(frame, max_depth=0.7)
    z = frame.depth_m()
    assert len(near) == np.count_nonzero((z > 0) & (z <= 0.7)) < len(full)


def test_a_good_frame_passes(frame):
    assert check_frame(frame) is None
    assert check_frame(frame, (HEIGHT, WIDTH)) is None


def test_bad_frames_are_rejected_with_a_reason(frame):
    K, T = frame.K, frame.T_world_camera
    empty = DepthFrame(np.zeros((HEIGHT, WIDTH), np.float32), K, T, 0.0, "c")
    assert "no valid depth" in check_frame(empty)
    nan = DepthFrame(np.full((HEIGHT, WIDTH), np.nan, np.float32), K, T, 0.0, "c")
    assert "no valid depth" in check_frame(nan)
    small = DepthFrame(np.ones((60, 80), np.float32), K, T, 0.0, "c")
    assert "wrong size 80x60" in check_frame(small, (HEIGHT, WIDTH))
    T_bad = T.copy()
    T_bad[0, 3] = np.nan
    assert "pose" in check_frame(DepthFrame(frame.depth, K, T_bad, 0.0, "c"))
    T_skew = T.copy()
    T_skew[:3, :3] *= 2.0
    assert "rotation" in check_frame(DepthFrame(frame.depth, K, T_skew, 0.0, "c"))
    K_bad = K.copy()
    K_bad[0, 0] = 0.0
    assert "intrinsics" in check_frame(DepthFrame(frame.depth, K_bad, T, 0.0, "c"))


def test_voxel_downsample_keeps_one_mean_per_voxel():
    rng = np.random.default_rng(0)
    centres = np.array([[0.05, 0.05, 0.05], [0.25, 0.05, 0.05], [0.05, 0.45, 0.15]])
    pts = np.repeat(centres, 50, axis=0) + rng.uniform(-0.02, 0.02, (150, 3))
    out = voxel_downsample(pts, 0.1)
    assert out.shape == (3, 3)
    assert np.allclose(out, [pts[i * 50 : (i + 1) * 50].mean(axis=0) for i in range(3)])
    assert len(voxel_downsample(pts, 0.001)) == 150
