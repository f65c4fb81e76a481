"""The twin's simulated depth camera (a :class:`~robodress.perception.camera.CameraSource`).

Two paths give the same geometry: ``"gl"`` renders the whole scene's depth with MuJoCo's
renderer (EGL or OSMesa, see :mod:`robodress.hal.sim.gl`); ``"cpu"`` rasterises the
cloth (every flex) and the collision capsules and spheres in numpy
(:mod:`robodress.hal.sim.raster`), so depth works without GL (it does not see the
rig's visual boxes or the floor). ``"auto"`` uses GL when it can and says once when
it falls back. MuJoCo's ray casts pass through flexes in 4.0.1, so they are not used.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from robodress.errors import ConfigError, DependencyError
from robodress.hal.sim.gl import OffscreenRenderer
from robodress.hal.sim.raster import rasterize_surface, render_depth, to_optical
from robodress.perception.camera import DepthFrame, intrinsics_from_fovy, scaled_intrinsics
from robodress.perception.markers import MarkerLayout

log = logging.getLogger(__name__)

MODES = ("auto", "gl", "cpu")
#: MuJoCo camera axes (x right, y up, looking along -z) to the optical frame (y down, z fwd).
MJ_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])


def flex_meshes(model: mujoco.MjModel, data: mujoco.MjData) -> list[tuple[np.ndarray, np.ndarray]]:
    """Current triangle meshes of every 2-D flex, world frame: (vertices, faces) each."""
    return [flex_mesh(model, data, f) for f in range(model.nflex) if model.flex_dim[f] == 2]


def flex_mesh(model: mujoco.MjModel, data: mujoco.MjData, f: int) -> tuple[np.ndarray, np.ndarray]:
    """The current triangle mesh of flex ``f``, world frame: (vertices (n, 3), faces (m, 3))."""
    vadr, vnum = int(model.flex_vertadr[f]), int(model.flex_vertnum[f])
    enum = int(model.flex_elemnum[f])
    dadr = int(model.flex_elemdataadr[f])
    faces = model.flex_elem[dadr : dadr + 3 * enum].reshape(enum, 3)
    return data.flexvert_xpos[vadr : vadr + vnum].copy(), faces.astype(np.int64)


#: Colours of the twin's colour image (RGB): the cloth, the rest of the scene, nothing.
CLOTH_RGB = (215, 210, 200)
SCENE_RGB = (110, 105, 100)
EMPTY_RGB = (40, 40, 45)


@dataclass(frozen=True)
class GarmentPaint:
    """Dots painted on the twin's garment, for its camera's colour image.

    Attributes:
        flex_id: The garment's flex.
        rest: The garment's rest shape [m], shape (n, 3), flex vertex order.
        layout: The dots (centred on template vertices of the same order).
        scale: Colour pixels per depth pixel along a row (a colour camera finer than
            the depth, as an OAK's is).
    """

    flex_id: int
    rest: np.ndarray
    layout: MarkerLayout
    scale: int = 1


def collision_capsules(
    model: mujoco.MjModel, data: mujoco.MjData, groups: tuple[int, ...]
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """World capsules (p0, p1, radius) of the capsule and sphere geoms in ``groups``."""
    out = []
    for g in range(model.ngeom):
        if int(model.geom_group[g]) not in groups:
            continue
        gtype = model.geom_type[g]
        pos = data.geom_xpos[g]
        r = float(model.geom_size[g, 0])
        if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
            out.append((pos.copy(), pos.copy(), r))
        elif gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
            out.append((pos - axis, pos + axis, r))
    return out


class SimDepthCamera:
    """A depth camera fixed in the scene (an MJCF ``camera``).

    Args:
        model: The scene model.
        data: The live data (read at each :meth:`read`).
        camera: Camera name in the model.
        width: Image width [px].
        height: Image height [px].
        mode: ``"auto"``, ``"gl"`` or ``"cpu"``.
        max_depth: Farther surfaces read as 0 [m].
        capsule_groups: Geom groups the CPU path draws (1 = the collision class).
        uint16: Give depth as uint16 millimetres (as depthai does) instead of float metres.
        paint: Dots on the garment: frames then carry a colour image (CPU path only).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        camera: str,
        width: int = 160,
        height: int = 120,
        mode: str = "auto",
        max_depth: float = 4.0,
        capsule_groups: tuple[int, ...] = (1,),
        uint16: bool = False,
        paint: GarmentPaint | None = None,
    ) -> None:
        if mode not in MODES:
            raise ConfigError(None, "camera.mode", f"unknown mode {mode!r}", MODES)
        self.cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.cam_id < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise ConfigError(None, "camera", f"no camera {camera!r} in the scene", names)
        self.model, self.data = model, data
        self.frame_id = camera
        self.width, self.height = int(width), int(height)
        self.max_depth = float(max_depth)
        self.capsule_groups = capsule_groups
        self.uint16 = uint16
        self.K = intrinsics_from_fovy(self.width, self.height, float(model.cam_fovy[self.cam_id]))
        self._renderer: OffscreenRenderer | None = None
        if paint is not None and mode == "gl":
            raise ConfigError(None, "camera.render", "a painted garment needs the cpu renderer")
        self.paint = paint
        self.mode = "cpu" if paint is not None else self._choose(mode)
        if paint is not None:
            self._dots = cKDTree(paint.rest[paint.layout.vertex_ids])

    def _choose(self, mode: str) -> str:
        if mode == "cpu":
            return "cpu"
        try:
            self._renderer = OffscreenRenderer(self.model, self.width, self.height)
        except DependencyError as exc:
            if mode == "gl":
                raise
            log.warning("depth camera %r: %s; using the CPU rasteriser", self.frame_id, exc)
            return "cpu"
        return "gl"

    def pose(self) -> np.ndarray:
        """``T_world_camera`` of the optical frame now, shape (4, 4)."""
        T = np.eye(4)
        T[:3, :3] = self.data.cam_xmat[self.cam_id].reshape(3, 3) @ MJ_TO_OPTICAL
        T[:3, 3] = self.data.cam_xpos[self.cam_id]
        return T

    def read(self) -> DepthFrame:
        """The depth image of the current state (float metres, or uint16 mm)."""
        T = self.pose()
        if self.mode == "gl" and self._renderer is not None:
            z = self._renderer.depth(self.data, self.cam_id)
            z = np.where(z < self.max_depth, z, 0.0).astype(np.float32)
        else:
            meshes = flex_meshes(self.model, self.data)
            caps = collision_capsules(self.model, self.data, self.capsule_groups)
            z = render_depth(self.K, T, self.width, self.height, meshes, caps, self.max_depth)
        image = None if self.paint is None else self._image(T, z)
        frame = DepthFrame(z, self.K.copy(), T, float(self.data.time), self.frame_id, image)
        if self.uint16:
            frame = DepthFrame(frame.depth_mm(), frame.K, T, frame.stamp, self.frame_id, image)
        return frame

    def _image(self, T: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """The colour image registered to ``depth``: plain cloth with its dots, a grey scene."""
        paint = self.paint
        assert paint is not None
        verts, faces = flex_mesh(self.model, self.data, paint.flex_id)
        s = paint.scale
        K = scaled_intrinsics(self.K, s)
        zc, face, bary = rasterize_surface(
            s * self.height, s * self.width, K, to_optical(verts, T), faces
        )
        if s > 1:  # the scene's depth at the colour pixels (nearest depth pixel)
            depth = np.repeat(np.repeat(depth, s, axis=0), s, axis=1)
        image = np.empty((s * self.height, s * self.width, 3), dtype=np.uint8)
        image[:] = EMPTY_RGB
        image[depth > 0] = SCENE_RGB
        # not behind a limb (the depth pixel's tolerance covers its s x s colour pixels)
        cloth = (face >= 0) & (depth > 0) & (zc <= depth + (1e-4 if s == 1 else 0.01))
        image[cloth] = CLOTH_RGB
        on = np.flatnonzero(cloth.reshape(-1))
        tri = faces[face.reshape(-1)[on]]
        rest = np.einsum("pk,pkc->pc", bary.reshape(-1, 3)[on], paint.rest[tri])
        dist, dot = self._dots.query(rest, distance_upper_bound=paint.layout.radius)
        hit = np.isfinite(dist)
        colours = paint.layout.palette[paint.layout.colours[dot[hit]]]
        image.reshape(-1, 3)[on[hit]] = colours
        return image

    def close(self) -> None:
        """Free the GL context, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
