"""MP4 video of a twin run, rendered offscreen (EGL or OSMesa) and written by ffmpeg.

A :class:`VideoRecorder` is a tick observer of :class:`~robodress.hal.sim.SimBackend`:
it renders a frame whenever sim time passes the next frame time. Without a GL backend
it logs one clear message (naming the Debian packages) and records nothing; the run
goes on.
"""

from __future__ import annotations

import copy
import logging
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from robodress.errors import DependencyError
from robodress.hal.sim.gl import OffscreenRenderer

log = logging.getLogger(__name__)

#: The default view: from the front right, on the rig's workspace ([m], [deg]).
VIEW_LOOKAT = (0.3, -0.05, 1.0)
VIEW_DISTANCE, VIEW_AZIMUTH, VIEW_ELEVATION = 1.5, 200.0, -18.0
#: The rig's limb capsules in the video: translucent grey over its dark servos, so the
#: cloth (blue) and the body (skin) stand apart from the robot.
ROBOT_RGBA = (0.62, 0.63, 0.66, 0.35)
LIMB_CAPSULE_GROUP = 1  # the ``collision`` class: the rig's capsules and the body's parts


def video_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of ``model`` to render the video with: the rig's capsules in grey.

    Only the video's copy changes; the twin's cameras see the scene's own colours.
    """
    m = copy.copy(model)
    robot = (m.geom_group == LIMB_CAPSULE_GROUP) & (m.geom_bodyid != 0)  # body parts: world
    m.geom_rgba[robot] = ROBOT_RGBA
    m.geom_matid[robot] = -1
    return m


def workspace_camera(
    lookat: tuple[float, float, float] = VIEW_LOOKAT,
    distance: float = VIEW_DISTANCE,
    azimuth: float = VIEW_AZIMUTH,
    elevation: float = VIEW_ELEVATION,
) -> mujoco.MjvCamera:
    """A free camera looking at ``lookat`` [m] from ``distance`` [m], angles [deg]."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


class VideoRecorder:
    """Record the run as an MP4 (H.264 via imageio-ffmpeg).

    Args:
        path: Output file (``.mp4``).
        fps: Frames per second of sim time.
        width: Frame width [px] (a multiple of 16 keeps ffmpeg from resizing).
        height: Frame height [px].
        camera: A model camera's name, or None for :func:`workspace_camera`.
        strict: Raise :class:`DependencyError` instead of logging when GL is missing.
    """

    def __init__(
        self,
        path: str | Path,
        fps: float = 25.0,
        width: int = 640,
        height: int = 480,
        camera: str | None = None,
        strict: bool = False,
    ) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self.width, self.height = int(width), int(height)
        self.camera: str | mujoco.MjvCamera = camera if camera else workspace_camera()
        self.strict = strict
        self.frames = 0
        self.enabled = True
        self._renderer: OffscreenRenderer | None = None
        self._writer: Any = None
        self._next = 0.0

    def on_tick(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Render a frame if one is due at the current sim time."""
        if not self.enabled or data.time + 1e-9 < self._next:
            return
        renderer = self._renderer if self._renderer is not None else self._open(model)
        if renderer is None:
            return
        self._writer.append_data(renderer.rgb(data, self.camera))
        self.frames += 1
        self._next = self.frames / self.fps

    def _open(self, model: mujoco.MjModel) -> OffscreenRenderer | None:
        try:
            self._renderer = OffscreenRenderer(video_model(model), self.width, self.height)
        except DependencyError as exc:
            if self.strict:
                raise
            log.warning("no video: %s; the run goes on without it", exc)
            self.enabled = False
            return None
        import imageio.v2 as imageio

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = imageio.get_writer(
            str(self.path), fps=self.fps, codec="libx264", quality=7, macro_block_size=16
        )
        return self._renderer

    def close(self) -> None:
        """Finish the file and free the renderer (idempotent)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            log.info("video: %d frames -> %s", self.frames, self.path)
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def snapshot(
    model: mujoco.MjModel, data: mujoco.MjData, width: int = 640, height: int = 480
) -> np.ndarray:
    """One colour image of the workspace, shape (h, w, 3) uint8 (needs GL)."""
    r = OffscreenRenderer(video_model(model), width, height)
    try:
        return r.rgb(data, workspace_camera())
    finally:
        r.close()
