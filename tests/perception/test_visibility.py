"""Visibility by rendered depth (the benchmark's ground truth) and the estimator's test."""

from __future__ import annotations

import numpy as np

from robodress.hal.sim import SimBackend
from robodress.perception.visibility import CameraView, project, to_pixels, visible_vertices

from .conftest import HEIGHT, WIDTH, render


def _two_planes():
    """A 20 cm square grid at z = 0.3 in front of a 60 cm one at z = 0 (world z up)."""
    u, v = np.meshgrid(np.linspace(-0.1, 0.1, 11), np.linspace(-0.1, 0.1, 11))
    front = np.stack([u.ravel(), v.ravel(), np.full(u.size, 0.3)], axis=1)
    back = front.copy()
    back[:, :2] *= 3.0
    back[:, 2] = 0.0
    i = np.arange(10)
    a = (i[:, None] * 11 + i[None, :]).ravel()
    faces = np.concatenate([np.stack([a, a + 1, a + 12], 1), np.stack([a, a + 12, a + 11], 1)])
    return np.r_[front, back], np.r_[faces, faces + 121]


def _top_camera():
    from robodress.perception.camera import intrinsics_from_fovy

    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down -z
    T[:3, 3] = [0.0, 0.0, 1.0]
    return intrinsics_from_fovy(WIDTH, HEIGHT, 60.0), T


def test_a_plane_hides_the_part_of_another_behind_it():
    verts, faces = _two_planes()
    K, T = _top_camera()
    frame = render(K, T, verts, faces)
    vis = visible_vertices(verts, K, T, frame.depth_m(), 0.01)
    front, back = vis[:121], vis[121:]
    assert front.all()
    # the front grid's shadow on the back plane, seen from the camera 1 m up
    covered = np.all(np.abs(verts[121:, :2]) < 0.1 / 0.7, axis=1)
    assert not back[covered].any()
    u, v, _ = to_pixels(verts[121:], K, T)
    in_image = (u > 0) & (u < WIDTH - 1) & (v > 0) & (v < HEIGHT - 1)
    assert back[~covered & in_image].all()
    assert not back[~in_image].any()


def test_project_tells_hidden_on_cloth_and_free_space_apart():
    verts, faces = _two_planes()
    K, T = _top_camera()
    frame = render(K, T, verts[:121], faces[:200])  # only the front grid is measured
    cloth = frame.depth_m() > 0
    view = CameraView(K, T, frame.depth_m(), cloth)
    probe = np.array(
        [
            [0.0, 0.0, 0.3],  # on the measured grid
            [0.0, 0.0, 0.0],  # behind it: hidden
            [0.0, 0.0, 0.5],  # in front of it: the camera saw through this point
            [0.25, 0.0, 0.0],  # beside it, nothing measured: free space
            [3.0, 0.0, 0.0],  # outside the image
        ]
    )
    visible, on_cloth, free = project(probe, view, 0.02)
    assert visible.tolist() == [True, False, True, True, False]
    assert on_cloth.tolist() == [True, False, True, False, False]
    assert free.tolist() == [False, False, True, True, False]


def test_visibility_on_a_rendered_twin_frame(sleeve_scene):
    with SimBackend(sleeve_scene) as backend:
        backend.wait_for_tick()
        frame = backend.depth_camera(mode="cpu").read()
        truth = backend.cloth_observation().vertices
    vis = visible_vertices(truth, frame.K, frame.T_world_camera, frame.depth_m(), 0.01)
    # a hanging tube seen from one side: its near half, not its far half
    assert 0.2 < vis.mean() < 0.75
    cam = frame.T_world_camera[:3, 3]
    d = np.linalg.norm(truth - cam, axis=1)
    assert d[vis].mean() < d[~vis].mean()
    # moved 5 cm away from the camera, the seen vertices are no longer on the surface
    away = truth + 0.05 * (truth - cam) / d[:, None]
    assert (
        visible_vertices(away, frame.K, frame.T_world_camera, frame.depth_m(), 0.01)[vis].mean()
        < 0.1
    )


def test_holes_next_to_measurements_are_not_empty_space():
    from robodress.perception.visibility import empty_pixels

    depth = np.zeros((20, 30))
    depth[5:15, 5:15] = 1.0
    depth[9, 9] = 0.0  # a one-pixel hole inside the surface
    depth[5:15, 14:16] = 0.0  # a two-pixel band at its edge
    empty = empty_pixels(depth, 2)
    assert not empty[9, 9] and not empty[10, 15]
    assert empty[0, 0] and empty[10, 25]
    assert not empty[5:15, 5:14].any()
