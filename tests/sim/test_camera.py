"""The simulated depth camera: a known plane on both paths, the cloth in the scene."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robodress.errors import ConfigError, DependencyError
from robodress.hal.sim import SimBackend
from robodress.hal.sim.camera import SimDepthCamera
from robodress.hal.sim.raster import render_depth
from robodress.perception.camera import CameraSource, DepthFrame, intrinsics_from_fovy

PLANE_XML = """<mujoco><visual><global offwidth="320" offheight="240"/></visual>
<worldbody>
 <camera name="cam" pos="0.05 -0.02 1.0" xyaxes="1 0 0 0 1 0" fovy="60"/>
 <flexcomp name="plane" type="grid" count="41 41 1" spacing="0.04 0.04 0.04" dim="2"
           radius="0.001" mass="0.1" pos="0 0 0.3" euler="25 10 0">
   <edge equality="true"/>
 </flexcomp>
</worldbody></mujoco>"""


@pytest.fixture(scope="module")
def plane():
    m = mujoco.MjModel.from_xml_string(PLANE_XML)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def _plane_depth(frame: DepthFrame, points_world: np.ndarray) -> np.ndarray:
    """Analytic optical-axis depth of the plane through the points, per pixel."""
    c = points_world.mean(axis=0)
    n = np.linalg.svd(points_world - c)[2][2]
    R, p = frame.T_world_camera[:3, :3], frame.T_world_camera[:3, 3]
    n_c, p0 = R.T @ n, R.T @ (c - p)
    h, w = frame.shape
    K = frame.K
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones((h, w))], -1)
    return (n_c @ p0) / (rays @ n_c)


def _check_plane(frame: DepthFrame, verts: np.ndarray, tol: float) -> None:
    z = frame.depth_m()
    expected = _plane_depth(frame, verts)
    hit = z > 0
    assert hit.mean() > 0.9  # the tilted plane fills the view
    assert np.median(np.abs(z - expected)[hit]) < tol
    assert np.percentile(np.abs(z - expected)[hit], 99) < 5 * tol


def test_cpu_depth_matches_a_known_tilted_plane(plane):
    m, d = plane
    cam = SimDepthCamera(m, d, "cam", 160, 120, mode="cpu")
    frame = cam.read()
    assert isinstance(cam, CameraSource)
    assert frame.frame_id == "cam" and frame.depth.dtype == np.float32
    _check_plane(frame, d.flexvert_xpos, 1e-4)
    # the world points of the image lie on the plane
    pts = frame.points_world()
    c = d.flexvert_xpos.mean(axis=0)
    n = np.linalg.svd(d.flexvert_xpos - c)[2][2]
    assert np.abs((pts - c) @ n).max() < 1e-3


def test_gl_depth_matches_the_same_plane(plane):
    m, d = plane
    try:
        cam = SimDepthCamera(m, d, "cam", 160, 120, mode="gl")
    except DependencyError as exc:
        pytest.skip(f"no GL backend: {exc}")
    try:
        frame = cam.read()
    finally:
        cam.close()
    _check_plane(frame, d.flexvert_xpos, 1e-3)  # the GL depth buffer is float32


def test_capsule_depth_is_exact():
    K = intrinsics_from_fovy(65, 49, 50.0)  # odd sizes: a pixel centre on the axis
    T = np.eye(4)  # optical frame = world: looking along +z
    r = 0.05
    z = render_depth(K, T, 65, 49, [], [(np.array([0.0, 0.0, 1.0]),) * 2 + (r,)], 4.0)
    cy, cx = int(K[1, 2]), int(K[0, 2])
    # pixel centre (cx, cy) is on the optical axis: the sphere's front at z = 1 - r
    assert z[cy, cx] == pytest.approx(1.0 - r, abs=1e-3)
    assert z[0, 0] == 0.0
    seg = (np.array([-0.2, 0.0, 1.5]), np.array([0.2, 0.0, 1.5]), 0.05)
    z2 = render_depth(K, T, 65, 49, [], [seg], 4.0)
    assert z2[cy, cx] == pytest.approx(1.45, abs=1e-3)


def test_depth_frame_units_and_validation():
    K = intrinsics_from_fovy(4, 3, 60.0)
    f = DepthFrame(np.full((3, 4), 1.2345, np.float32), K, np.eye(4), 0.0, "c")
    mm = f.depth_mm()
    assert mm.dtype == np.uint16 and mm[0, 0] in (1234, 1235)
    g = DepthFrame(mm, K, np.eye(4), 0.0, "c")
    assert g.depth_m()[0, 0] == pytest.approx(1.2345, abs=1e-3)
    with pytest.raises(ConfigError):
        DepthFrame(np.zeros(3), K, np.eye(4), 0.0, "c")


def test_scene_camera_sees_the_hanging_sleeve(sleeve_scene):
    with SimBackend(sleeve_scene) as robot:
        cam = robot.depth_camera(mode="cpu")
        frame = cam.read()
        assert frame.stamp == pytest.approx(robot.data.time)
        pts = frame.points_world()
        cloth = robot.cloth_observation().vertices
        # some of the image is cloth: points within a few mm of the mesh's vertices
        near = np.min(np.linalg.norm(pts[:, None, :] - cloth[None, ::4, :], axis=2), axis=1)
        assert (near < 0.03).sum() > 200
        with pytest.raises(ConfigError, match="valid"):
            robot.depth_camera(camera="nope")
