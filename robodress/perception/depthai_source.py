"""A Luxonis OAK stereo camera as a :class:`~robodress.perception.camera.CameraSource` (depthai v3).

The device pipeline: the colour camera (``CAM_A``) gives an undistorted RGB output of
the requested size; ``StereoDepth`` (its own left/right cameras) gives depth aligned to
that colour camera at the same size; a ``Sync`` node pairs each depth frame with the
colour frame of the same moment. Every :meth:`DepthaiCamera.read` converts one pair on
the host with :func:`depth_frame_from_dai`: uint16 millimetre depth, the RGB image,
``K`` from the frame's own transformation (or the device calibration,
``CalibrationHandler.getCameraIntrinsics``), the middle of the exposure as the stamp and
the sequence number. depthai stamps frames on its host clock (``dai::Clock``, a steady
clock): on Linux that is :func:`time.monotonic`, the clock of the Dynamixel backend.

depthai is imported only when used (the ``camera`` extra); a missing depthai raises
:class:`~robodress.errors.DependencyError`, a missing or failing device
:class:`~robodress.errors.HardwareError`. The host-side conversion needs no device and
is what the tests exercise; never build a device pipeline without a device (depthai
waits about 12 s before it fails).
"""

from __future__ import annotations

import datetime
import logging
from types import ModuleType
from typing import Any

import numpy as np

from robodress.errors import ConfigError, DependencyError, HardwareError
from robodress.perception.camera import DepthFrame

log = logging.getLogger(__name__)

CAMERA_EXTRA = 'pip install "robodress[camera]"'
#: depthai's colour camera socket (the depth is aligned to it).
COLOR_SOCKET = "CAM_A"


def require_depthai() -> ModuleType:
    """The depthai module, or a :class:`DependencyError` naming the ``camera`` extra."""
    try:
        import depthai
    except ImportError as exc:
        raise DependencyError(
            f"the OAK camera needs depthai 3 (the camera extra): {CAMERA_EXTRA} ({exc})"
        ) from None
    return depthai


def frame_intrinsics(frame: Any, calibration: Any = None, socket: str = COLOR_SOCKET) -> np.ndarray:
    """``K`` (3, 3) of a depthai ``ImgFrame`` at its own size.

    The frame's transformation knows every crop and scale applied on the device; the
    device calibration (``calibration``, a ``CalibrationHandler``) is the fallback.

    Raises:
        ConfigError: Neither gives intrinsics.
    """
    w, h = int(frame.getWidth()), int(frame.getHeight())
    tr = frame.getTransformation()
    if tr is not None and tr.isValid():
        K = np.asarray(tr.getIntrinsicMatrix(), dtype=float)
        if K.shape == (3, 3) and K[0, 0] > 0 and K[1, 1] > 0:
            return K
    if calibration is not None:
        dai = require_depthai()
        K = np.asarray(
            calibration.getCameraIntrinsics(getattr(dai.CameraBoardSocket, socket), w, h), float
        )
        if K.shape == (3, 3) and K[0, 0] > 0:
            return K
    raise ConfigError(None, "intrinsics", f"the {w}x{h} frame has no valid intrinsics")


def _image_rgb(frame: Any) -> np.ndarray:
    dai = require_depthai()
    kind = frame.getType()
    T = dai.ImgFrame.Type
    img = np.asarray(frame.getFrame())
    if kind == T.RGB888i:
        return np.ascontiguousarray(img.reshape(frame.getHeight(), frame.getWidth(), 3))
    if kind == T.BGR888i:
        return np.ascontiguousarray(img.reshape(frame.getHeight(), frame.getWidth(), 3)[..., ::-1])
    if kind == T.RGB888p:
        return np.ascontiguousarray(np.moveaxis(img.reshape(3, frame.getHeight(), -1), 0, -1))
    raise ConfigError(None, "image", f"colour frames must be RGB888i/BGR888i/RGB888p, got {kind}")


def depth_frame_from_dai(
    depth: Any,
    T_world_camera: np.ndarray,
    frame_id: str,
    image: Any = None,
    calibration: Any = None,
) -> DepthFrame:
    """One depthai depth ``ImgFrame`` (and its colour frame) as a :class:`DepthFrame`.

    Args:
        depth: The depth frame (``RAW16``, millimetres), aligned to the colour camera.
        T_world_camera: Pose of the colour camera's optical frame in the world, (4, 4).
        frame_id: Name of the camera.
        image: The colour frame of the same moment (``RGB888i``, same size), or None.
        calibration: The device's ``CalibrationHandler``, for frames without intrinsics.

    Raises:
        ConfigError: Not a 16-bit depth frame, or the colour frame's size differs.
    """
    dai = require_depthai()
    if depth.getType() != dai.ImgFrame.Type.RAW16:
        raise ConfigError(None, "depth", f"depth frames must be RAW16 (mm), got {depth.getType()}")
    h, w = int(depth.getHeight()), int(depth.getWidth())
    raw = np.asarray(depth.getData())
    if raw.size != 2 * w * h:
        raise ConfigError(None, "depth", f"{raw.size} bytes do not make a {w}x{h} RAW16 frame")
    z = raw.view(np.uint16).reshape(h, w).copy()
    rgb = None
    if image is not None:
        rgb = _image_rgb(image)
        if rgb.shape[:2] != (h, w):
            raise ConfigError(
                None, "image", f"colour {rgb.shape[1]}x{rgb.shape[0]} vs depth {w}x{h}"
            )
    K = frame_intrinsics(depth, calibration)
    stamp = depth.getTimestamp(dai.CameraExposureOffset.MIDDLE).total_seconds()
    return DepthFrame(z, K, np.asarray(T_world_camera, float), float(stamp), frame_id, rgb)


class DepthaiCamera:
    """An OAK camera: stereo depth aligned to the colour camera (see the module docstring).

    Args:
        T_world_camera: Pose of the colour camera's optical frame in the world (the
            hw_config's ``camera.T_world_camera``), shape (4, 4).
        size: Output width and height of both images [px].
        fps: Frame rate [Hz].
        serial: The device's serial (MxId / device id), or None for the first found.
        frame_id: Name of the camera in the frames.
        timeout_s: How long :meth:`read` waits for a frame [s].

    The device is opened by :meth:`open` (or on the first :meth:`read`); use
    :meth:`close` or a ``with`` block.
    """

    def __init__(
        self,
        T_world_camera: np.ndarray,
        size: tuple[int, int] = (640, 400),
        fps: float = 30.0,
        serial: str | None = None,
        frame_id: str = "oak",
        timeout_s: float = 1.0,
    ) -> None:
        T = np.asarray(T_world_camera, dtype=float)
        if T.shape != (4, 4):
            raise ConfigError(None, "camera.T_world_camera", "must be a 4x4 matrix")
        self.T_world_camera = T
        self.size = (int(size[0]), int(size[1]))
        self.fps = float(fps)
        self.serial = serial
        self.frame_id = frame_id
        self.timeout_s = float(timeout_s)
        self.calibration: Any = None
        self._device: Any = None
        self._pipeline: Any = None
        self._queue: Any = None

    @classmethod
    def from_entry(cls, entry: Any, **kwargs: Any) -> DepthaiCamera:
        """The OAK a hw_config's ``camera`` entry describes (its serial and pose).

        ``kwargs`` go to the constructor (size, fps, frame_id, timeout_s).
        """
        if not str(entry.kind).lower().startswith("oak"):
            raise ConfigError(None, "camera.kind", f"{entry.kind!r} is not an OAK camera",
                              ["oak-d", "oak-d-lite", "oak-d-pro"])
        return cls(np.asarray(entry.T_world_camera, float), serial=entry.serial, **kwargs)

    def _open_device(self, dai: ModuleType) -> Any:
        found = dai.Device.getAllAvailableDevices()
        ids = [d.getDeviceId() for d in found]
        if self.serial is not None:
            match = [d for d in found if d.getDeviceId() == self.serial]
            if not match:
                raise HardwareError(f"no OAK with serial {self.serial!r} found (found: {ids})")
            info = match[0]
        elif found:
            info = found[0]
        else:
            raise HardwareError(
                "no OAK device found: check the USB cable and the udev rules "
                "(depthai's 80-movidius.rules)"
            )
        try:
            return dai.Device(info)
        except RuntimeError as exc:
            raise HardwareError(f"cannot open the OAK {info.getDeviceId()}: {exc}") from None

    def open(self) -> DepthaiCamera:
        """Connect to the device and start the pipeline."""
        if self._pipeline is not None:
            return self
        dai = require_depthai()
        device = self._open_device(dai)
        try:
            p = dai.Pipeline(device)
            color = p.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_A)
            color_out = color.requestOutput(
                self.size, dai.ImgFrame.Type.RGB888i, fps=self.fps, enableUndistortion=True
            )
            stereo = p.create(dai.node.StereoDepth).build(True, size=self.size, fps=self.fps)
            stereo.setDepthAlign(dai.CameraBoardSocket.CAM_A)
            stereo.setOutputSize(*self.size)
            stereo.setSubpixel(True)
            stereo.setLeftRightCheck(True)
            sync = p.create(dai.node.Sync)
            sync.setSyncThreshold(datetime.timedelta(seconds=0.5 / self.fps))
            stereo.depth.link(sync.inputs["depth"])
            color_out.link(sync.inputs["color"])
            self._queue = sync.out.createOutputQueue(maxSize=2, blocking=False)
            p.start()
        except RuntimeError as exc:
            device.close()
            raise HardwareError(f"the OAK pipeline did not start: {exc}") from None
        self.calibration = device.readCalibration()
        self._device, self._pipeline = device, p
        log.info("OAK %s open: %dx%d at %g Hz", device.getDeviceId(), *self.size, self.fps)
        return self

    def read(self) -> DepthFrame:
        """The latest synchronised depth and colour frames.

        Raises:
            HardwareError: No frame within ``timeout_s`` or the device failed.
        """
        self.open()
        try:
            group = self._queue.get(datetime.timedelta(seconds=self.timeout_s))
        except RuntimeError as exc:
            raise HardwareError(f"the OAK stopped sending frames: {exc}") from None
        if group is None:
            raise HardwareError(f"no frame from the OAK within {self.timeout_s:g} s")
        return depth_frame_from_dai(
            group["depth"], self.T_world_camera, self.frame_id, group["color"], self.calibration
        )

    def close(self) -> None:
        """Stop the pipeline and release the device (idempotent)."""
        if self._pipeline is not None:
            self._pipeline.stop()
            self._pipeline = None
        if self._device is not None:
            self._device.close()
            self._device = None

    def __enter__(self) -> DepthaiCamera:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()
