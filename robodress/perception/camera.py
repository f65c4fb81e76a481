"""The camera interface: depth frames with intrinsics and pose, and sources that give them.

Conventions (as OpenCV and depthai): pixel (row, col) = (v, u); the optical frame has x
right, y down, z forward; ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` maps a point
(x, y, z) in the optical frame to u = fx x / z + cx, v = fy y / z + cy, with pixel
centres at integer (u, v). Depth is the z coordinate in the optical frame (not the ray
length); 0 means no measurement. ``T_world_camera`` (4 x 4) maps optical-frame points
to the world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from robodress.errors import ConfigError

MM_PER_M = 1000.0


@dataclass(frozen=True)
class DepthFrame:
    """One depth image.

    Attributes:
        depth: Depth per pixel, shape (h, w): float [m], or uint16 [mm] as depthai gives
            it; 0 = no measurement. Use :meth:`depth_m` for metres either way.
        K: Intrinsics, shape (3, 3).
        T_world_camera: Pose of the optical frame in the world, shape (4, 4).
        stamp: Time of the exposure on the source's clock [s].
        frame_id: Name of the camera (the optical frame).
        image: Optional colour image registered to the depth, uint8, shape (h, w, 3) or
            an integer multiple of it (s h, s w, 3): depth pixel (v, u) covers image
            pixels s v .. s v + s - 1 (and the same columns). See :meth:`image_scale`.
    """

    depth: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    stamp: float
    frame_id: str
    image: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.depth.ndim != 2:
            raise ConfigError(None, "depth", f"must be (h, w), got shape {self.depth.shape}")
        if self.depth.dtype not in (np.float32, np.float64, np.uint16):
            raise ConfigError(None, "depth", f"float metres or uint16 mm, got {self.depth.dtype}")
        if np.asarray(self.K).shape != (3, 3) or np.asarray(self.T_world_camera).shape != (4, 4):
            raise ConfigError(None, "K/T_world_camera", "K must be 3x3 and T_world_camera 4x4")
        if self.image is not None:
            h, w = self.depth.shape
            ih, iw = self.image.shape[:2]
            if self.image.ndim != 3 or ih % h or iw % w or ih // h != iw // w or ih < h:
                raise ConfigError(
                    None,
                    "image",
                    f"colour image {self.image.shape} must be (s h, s w, 3) for depth {(h, w)}",
                )

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) [px]."""
        return self.depth.shape  # type: ignore[return-value]

    @property
    def image_scale(self) -> int:
        """Colour pixels per depth pixel along a row (1 without an image)."""
        return 1 if self.image is None else self.image.shape[0] // self.depth.shape[0]

    def image_K(self) -> np.ndarray:
        """Intrinsics of the colour image (``K`` scaled by :attr:`image_scale`)."""
        return scaled_intrinsics(self.K, self.image_scale)

    def depth_m(self) -> np.ndarray:
        """Depth in metres (float64), 0 where there is no measurement. Shape (h, w)."""
        if self.depth.dtype == np.uint16:
            return self.depth.astype(np.float64) / MM_PER_M
        return self.depth.astype(np.float64)

    def depth_mm(self) -> np.ndarray:
        """Depth as uint16 millimetres (the depthai format), 0 = none. Shape (h, w)."""
        if self.depth.dtype == np.uint16:
            return self.depth.copy()
        mm = np.round(np.clip(self.depth, 0.0, 65.535) * MM_PER_M)
        return mm.astype(np.uint16)

    def points_camera(self) -> np.ndarray:
        """Measured pixels as points in the optical frame [m]. Shape (k, 3)."""
        z = self.depth_m()
        v, u = np.nonzero(z > 0)
        zz = z[v, u]
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        return np.stack([(u - cx) / fx * zz, (v - cy) / fy * zz, zz], axis=1)

    def points_world(self) -> np.ndarray:
        """Measured pixels as points in the world [m]. Shape (k, 3)."""
        p = self.points_camera()
        return p @ self.T_world_camera[:3, :3].T + self.T_world_camera[:3, 3]


@runtime_checkable
class CameraSource(Protocol):
    """Anything that gives depth frames: the twin's camera, a depthai device, a recording."""

    frame_id: str

    def read(self) -> DepthFrame:
        """The latest frame (blocking until one is available)."""
        ...

    def close(self) -> None:
        """Release the camera."""
        ...


def intrinsics_from_fovy(width: int, height: int, fovy_deg: float) -> np.ndarray:
    """K of a pinhole camera with square pixels and a vertical field of view [deg].

    The principal point is the image centre in pixel-centre coordinates
    ((w - 1) / 2, (h - 1) / 2), which is where MuJoCo's renderer puts it.
    """
    if width <= 0 or height <= 0 or not 0.0 < fovy_deg < 180.0:
        raise ConfigError(None, "camera", f"bad size {width}x{height} or fovy {fovy_deg}")
    f = 0.5 * height / np.tan(np.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def scaled_intrinsics(K: np.ndarray, scale: int) -> np.ndarray:
    """K of the same camera at ``scale`` times the pixels per row and column.

    Pixel centres sit at integers, so a principal point c becomes ``(c + 0.5) s - 0.5``.
    """
    out = np.array(K, dtype=float)
    if scale != 1:
        out[:2, :2] *= scale
        out[:2, 2] = (out[:2, 2] + 0.5) * scale - 0.5
    return out


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Direction of every pixel's ray in the optical frame, scaled to z = 1. Shape (h, w, 3)."""
    u = (np.arange(width) - K[0, 2]) / K[0, 0]
    v = (np.arange(height) - K[1, 2]) / K[1, 1]
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv, np.ones_like(uu)], axis=-1)
