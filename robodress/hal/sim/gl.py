"""Offscreen OpenGL rendering of a MuJoCo scene (colour and depth), headless.

The GL backend is chosen here rather than by ``MUJOCO_GL`` at import time, so it
works whatever was imported first: ``backend`` or ``$MUJOCO_GL`` if set (``egl``,
``osmesa`` or ``glfw``), else EGL, then OSMesa. On a machine without GPU, Mesa's
llvmpipe renders on the CPU (Debian packages ``libegl1 libgl1-mesa-dri`` for EGL,
``libosmesa6`` for OSMesa). Without any, :func:`open_gl` raises
:class:`~robodress.errors.DependencyError` naming them.
"""

from __future__ import annotations

import ctypes.util
import logging
import os

import mujoco
import numpy as np

from robodress.errors import DependencyError

log = logging.getLogger(__name__)

GL_HELP = (
    "no OpenGL backend for offscreen rendering: install the Debian packages "
    "libegl1 libgl1-mesa-dri (EGL) or libosmesa6 (OSMesa), or set MUJOCO_GL"
)
_OFFSCREEN = ("egl", "osmesa")
_LIBRARY = {"egl": "EGL", "osmesa": "OSMesa"}


def _context_class(name: str):  # noqa: ANN202 - a GLContext class of mujoco's
    if name == "egl":
        from mujoco.egl import GLContext
    elif name == "osmesa":
        from mujoco.osmesa import GLContext
    elif name == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise DependencyError(f"unknown GL backend {name!r} (egl, osmesa, glfw)")
    return GLContext


def open_gl(width: int, height: int, backend: str | None = None):  # noqa: ANN201 - GLContext
    """A current GL context able to render ``width`` x ``height``.

    Raises:
        DependencyError: No backend works (the message names the packages).
    """
    env = os.environ.get("MUJOCO_GL", "").strip().lower()
    pyopengl = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if backend:
        names = [backend]
    elif env in (*_OFFSCREEN, "glfw"):
        names = [env]
    elif pyopengl in _OFFSCREEN:  # PyOpenGL is bound to one platform per process
        names = [pyopengl]
    else:
        # Only try a platform whose library exists: a failed EGL import would bind
        # PyOpenGL to EGL and block OSMesa in this process.
        names = [n for n in _OFFSCREEN if ctypes.util.find_library(_LIBRARY[n])]
        if not names:
            raise DependencyError(f"{GL_HELP} (neither libEGL nor libOSMesa found)")
    errors = []
    for name in names:
        try:
            ctx = _context_class(name)(width, height)
            ctx.make_current()
            log.debug("GL backend %s", name)
            return ctx
        except (ImportError, OSError, RuntimeError, AttributeError, mujoco.FatalError) as exc:
            errors.append(f"{name}: {exc}")
    raise DependencyError(f"{GL_HELP} ({'; '.join(errors)})")


class OffscreenRenderer:
    """Render colour and depth images of a model from a camera, offscreen.

    Args:
        model: The model (its ``visual.global.offwidth/offheight`` bound the image size).
        width: Image width [px].
        height: Image height [px].
        backend: GL backend name, or None for the automatic choice.
    """

    def __init__(
        self, model: mujoco.MjModel, width: int, height: int, backend: str | None = None
    ) -> None:
        self.model = model
        self.width, self.height = int(width), int(height)
        if self.width > model.vis.global_.offwidth or self.height > model.vis.global_.offheight:
            raise DependencyError(
                f"image {width}x{height} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}"
            )
        self._gl = open_gl(self.width, self.height, backend)
        self._scene = mujoco.MjvScene(model, maxgeom=10000)
        self._option = mujoco.MjvOption()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # reversed z, as mujoco's
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._camera = mujoco.MjvCamera()

    def _update(self, data: mujoco.MjData, camera: str | int | mujoco.MjvCamera) -> None:
        if isinstance(camera, mujoco.MjvCamera):
            cam = camera
        else:
            cid = (
                camera
                if isinstance(camera, int)
                else mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            )
            if cid < 0:
                raise DependencyError(f"camera {camera!r} is not in the model")
            cam = self._camera
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = cid
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self.model, data, self._option, None, cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )

    def rgb(self, data: mujoco.MjData, camera: str | int | mujoco.MjvCamera) -> np.ndarray:
        """Colour image, shape (h, w, 3) uint8, row 0 at the top."""
        self._update(data, camera)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        out = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(out, None, self._rect, self._ctx)
        return np.flipud(out)

    def depth(self, data: mujoco.MjData, camera: str | int) -> np.ndarray:
        """Depth along the optical axis [m], shape (h, w) float64, row 0 at the top.

        Pixels that see nothing read the far clipping distance.
        """
        self._update(data, camera)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        raw = np.empty((self.height, self.width), dtype=np.float32)
        mujoco.mjr_readPixels(None, raw, self._rect, self._ctx)
        extent = self.model.stat.extent
        near = np.float32(self.model.vis.map.znear * extent)
        far = np.float32(self.model.vis.map.zfar * extent)
        # reversed-z perspective depth back to metres (as mujoco.Renderer does it)
        c_coef = np.float32(-0.5) * (-(far + near) / (far - near)) - np.float32(0.5)
        d_coef = np.float32(-0.5) * (-(np.float32(2) * far * near) / (far - near))
        z = d_coef / (raw.astype(np.float64) + c_coef)
        return np.flipud(z)

    def close(self) -> None:
        """Free the GL resources."""
        if self._ctx is not None:
            self._gl.make_current()
            self._ctx.free()
            self._ctx = None
            self._gl.free()
