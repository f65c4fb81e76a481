"""Shared pieces of the perception tests: a camera, a deformed sleeve, a twin scene."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.cloth import Garment, make_sleeve
from robodress.hal.sim import SceneParams, SimScene, build_scene
from robodress.hal.sim.raster import render_depth
from robodress.perception.camera import DepthFrame, intrinsics_from_fovy

WIDTH, HEIGHT = 160, 120


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_camera of an optical frame (z forward, y down) at ``eye`` facing ``target``."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


@pytest.fixture(scope="session")
def camera() -> tuple[np.ndarray, np.ndarray]:
    """K and T_world_camera of a camera 0.7 m in front of the origin, looking at it."""
    K = intrinsics_from_fovy(WIDTH, HEIGHT, 60.0)
    return K, look_at(np.array([0.7, -0.15, 0.05]), np.array([0.0, 0.0, -0.2]))


def render(K, T, vertices, faces, stamp=0.0, capsules=()) -> DepthFrame:
    z = render_depth(K, T, WIDTH, HEIGHT, [(vertices, faces)], list(capsules), 4.0)
    return DepthFrame(z, K, T, stamp, "test")


@pytest.fixture(scope="session")
def sleeve() -> Garment:
    return make_sleeve(0.06, 0.45, n_vertices=500)


def bend(vertices: np.ndarray, curvature: float) -> np.ndarray:
    """The sleeve (armhole at z = 0, running down -z) bent in the x-z plane.

    Its axis follows an arc of the given curvature [1/m] from the armhole (which stays
    put) and each ring turns with the axis: a smooth, nearly isometric deformation
    (1.0 moves the cuff about 7 cm).
    """
    v = np.asarray(vertices, dtype=float)
    d = -v[:, 2]
    theta = curvature * d
    out = np.empty_like(v)
    out[:, 0] = (1.0 - np.cos(theta)) / curvature + v[:, 0] * np.cos(theta)
    out[:, 1] = v[:, 1]
    out[:, 2] = -np.sin(theta) / curvature + v[:, 0] * np.sin(theta)
    return out


def world(vertices: np.ndarray) -> np.ndarray:
    """The sleeve's frame placed in the world: tilted 20 degrees about y."""
    a = np.radians(20.0)
    R = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    return vertices @ R.T + np.array([0.0, 0.0, 0.0])


def surface_samples(vertices, faces, n, rng) -> np.ndarray:
    """``n`` points spread uniformly over a triangle mesh. Shape (n, 3)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = rng.choice(len(faces), n, p=area / area.sum())
    a, b = rng.random(n), rng.random(n)
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = tri[f]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


@pytest.fixture(scope="session")
def sleeve_scene(rig) -> SimScene:
    """The twin's sleeve scene, coarse and briefly settled (fast to build)."""
    return build_scene(SceneParams(scene="sleeve", n_vertices=300, settle_time=1.0), rig=rig)
