"""The OAK source's host side: depthai frames to DepthFrames, depthai's own point cloud, errors.

No device pipeline is built here (depthai waits about 12 s for a device, then fails).
"""

from __future__ import annotations

import datetime
import sys
import time

import numpy as np
import pytest

from robodress.errors import ConfigError, DependencyError, HardwareError
from robodress.perception.camera import CameraSource
from robodress.perception.depthai_source import (
    DepthaiCamera,
    depth_frame_from_dai,
    frame_intrinsics,
    require_depthai,
)

dai = pytest.importorskip("depthai")

W, H = 160, 100
K = np.array([[120.0, 0.0, 79.5], [0.0, 118.0, 49.5], [0.0, 0.0, 1.0]])
T_WC = np.array([[0, 0, -1, 1.6], [1, 0, 0, 0], [0, -1, 0, 1.2], [0, 0, 0, 1]], float)


def synthetic_depth() -> np.ndarray:
    """A plane at 0.8 m, a box at 1.2 m, a hole; uint16 mm, shape (H, W)."""
    z = np.full((H, W), 800, np.uint16)
    z[50:, 80:] = 1200
    z[:, :30] = 0
    z[10:20, 100:130] = np.arange(900, 930, dtype=np.uint16)[None, :]
    return z


def transformation(K: np.ndarray, w: int, h: int):
    tr = dai.ImgTransformation(w, h)
    tr.setIntrinsicMatrix(K.tolist())
    ext = dai.Extrinsics()
    ext.toCameraSocket = dai.CameraBoardSocket.CAM_A
    ext.rotationMatrix = np.eye(3).tolist()
    ext.translation = dai.Point3f(0, 0, 0)
    return tr.setExtrinsics(ext)


def depth_img(z: np.ndarray, with_intrinsics: bool = True, seq: int = 42):
    f = dai.ImgFrame()
    f.setType(dai.ImgFrame.Type.RAW16)
    f.setWidth(z.shape[1])
    f.setHeight(z.shape[0])
    f.setData(np.ascontiguousarray(z).view(np.uint8).ravel())
    f.setSequenceNum(seq)
    if with_intrinsics:
        f.setTransformation(transformation(K, z.shape[1], z.shape[0]))
    return f


def color_img(rgb: np.ndarray, kind: str = "RGB888i"):
    f = dai.ImgFrame()
    f.setType(getattr(dai.ImgFrame.Type, kind))
    f.setWidth(rgb.shape[1])
    f.setHeight(rgb.shape[0])
    data = rgb[..., ::-1] if kind == "BGR888i" else rgb
    f.setData(np.ascontiguousarray(data).ravel())
    return f


def test_depth_and_colour_frames_convert():
    z = synthetic_depth()
    rgb = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    for kind in ("RGB888i", "BGR888i"):
        fr = depth_frame_from_dai(depth_img(z), T_WC, "oak", color_img(rgb, kind))
        assert fr.depth.dtype == np.uint16 and np.array_equal(fr.depth, z)
        assert np.array_equal(fr.image, rgb)
        assert np.allclose(fr.K, K) and np.array_equal(fr.T_world_camera, T_WC)
        assert fr.frame_id == "oak"
    # the stamp is on depthai's host clock, a steady clock: time.monotonic on Linux
    f = depth_img(z)
    f.setTimestamp(datetime.timedelta(seconds=time.monotonic()))
    assert abs(depth_frame_from_dai(f, T_WC, "oak").stamp - time.monotonic()) < 1.0


def test_intrinsics_fall_back_to_the_device_calibration():
    z = synthetic_depth()
    f = depth_img(z, with_intrinsics=False)
    with pytest.raises(ConfigError, match="no valid intrinsics"):
        frame_intrinsics(f)
    calib = dai.CalibrationHandler()
    # the calibration at 2x the size: depthai scales it to the frame's
    calib.setCameraIntrinsics(dai.CameraBoardSocket.CAM_A, (K * [[2], [2], [1]]).tolist(),
                              2 * W, 2 * H)
    K_cal = frame_intrinsics(f, calib)
    assert K_cal[0, 0] == pytest.approx(K[0, 0], rel=1e-6)
    assert K_cal[1, 1] == pytest.approx(K[1, 1], rel=1e-6)
    assert np.allclose(depth_frame_from_dai(f, T_WC, "oak", calibration=calib).K, K_cal)


def test_bad_frames_are_refused():
    z = synthetic_depth()
    f = dai.ImgFrame()
    f.setType(dai.ImgFrame.Type.GRAY8)
    f.setWidth(W)
    f.setHeight(H)
    f.setData(np.zeros(W * H, np.uint8))
    with pytest.raises(ConfigError, match="RAW16"):
        depth_frame_from_dai(f, T_WC, "oak")
    small = np.zeros((H // 2, W, 3), np.uint8)
    with pytest.raises(ConfigError, match="colour 160x50 vs depth 160x100"):
        depth_frame_from_dai(depth_img(z), T_WC, "oak", color_img(small))
    with pytest.raises(ConfigError, match="T_world_camera"):
        DepthaiCamera(np.eye(3))


def test_points_match_depthai_point_cloud_on_the_host():
    """depthai's own PointCloud node (run on the host) and DepthFrame.points_camera agree."""
    z = synthetic_depth()
    calib = dai.CalibrationHandler()
    calib.setCameraIntrinsics(dai.CameraBoardSocket.CAM_A, K.tolist(), W, H)
    p = dai.Pipeline(False)
    pc = p.create(dai.node.PointCloud)
    pc.setRunOnHost(True)
    pc.sync.setRunOnHost(True)
    pc.setDeviceCalibration("", calib)
    pc.initialConfig.setLengthUnit(dai.LengthUnit.METER)
    q_in = pc.inputDepth.createInputQueue()
    q_out = pc.outputPointCloud.createOutputQueue()
    p.start()
    try:
        # The host node can miss a frame sent while its threads are still starting (one
        # run in about 15 then waited for ever): send again until a cloud comes back.
        cloud, give_up = None, time.monotonic() + 30.0
        while cloud is None and time.monotonic() < give_up:
            q_in.send(depth_img(z))
            cloud = q_out.get(datetime.timedelta(seconds=0.5))
    finally:
        p.stop()
    assert cloud is not None, "depthai's host PointCloud node gave no cloud in 30 s"
    theirs = np.asarray(cloud.getPoints(), dtype=float)
    ours = depth_frame_from_dai(depth_img(z), T_WC, "oak").points_camera()
    assert ours.shape == theirs.shape == ((z > 0).sum(), 3)
    assert np.abs(ours - theirs).max() < 1e-5  # the same pixels in the same order [m]
    assert cloud.getMinZ() == pytest.approx(0.8) and cloud.getMaxZ() == pytest.approx(1.2)


def test_camera_from_the_hw_config_entry(rig):
    from robodress.hal.dynamixel.config import load_hw_config
    from robodress.hal.dynamixel.emulator.rig import REFERENCE_CONFIG

    entry = load_hw_config(REFERENCE_CONFIG, rig).file.camera
    cam = DepthaiCamera.from_entry(entry, size=(1280, 720))
    assert np.allclose(cam.T_world_camera, entry.T_world_camera) and cam.serial == entry.serial
    assert cam.size == (1280, 720)
    with pytest.raises(ConfigError, match="camera.kind: 'realsense' is not an OAK"):
        DepthaiCamera.from_entry(entry.model_copy(update={"kind": "realsense"}))


def test_missing_depthai_names_the_camera_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "depthai", None)
    with pytest.raises(DependencyError, match=r'pip install "robodress\[camera\]"'):
        require_depthai()
    cam = DepthaiCamera(T_WC)
    assert isinstance(cam, CameraSource)
    with pytest.raises(DependencyError, match="camera extra"):
        cam.read()


def test_no_device_is_a_hardware_error():
    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK is connected")
    t0 = time.monotonic()
    with pytest.raises(HardwareError, match="no OAK device found"):
        DepthaiCamera(T_WC).open()
    with pytest.raises(HardwareError, match="no OAK with serial 'abc'"):
        DepthaiCamera(T_WC, serial="abc").open()
    assert time.monotonic() - t0 < 5.0  # the device list is asked, no pipeline waits


@pytest.mark.hardware
def test_reads_frames_from_a_real_oak():
    with DepthaiCamera(T_WC, size=(640, 400)) as cam:
        frames = [cam.read() for _ in range(5)]
    f = frames[-1]
    assert f.depth.dtype == np.uint16 and f.shape == (400, 640)
    assert f.image is not None and f.image.shape == (400, 640, 3)
    assert (f.depth > 0).mean() > 0.3 and f.K[0, 0] > 100
    assert all(b.stamp > a.stamp for a, b in zip(frames, frames[1:]))
