"""The twin's HAL backend: position-controlled joints, real cloth, grip and release.

Joints behave like Dynamixel position mode with the profile velocity set to the joint's
speed limit: each physics substep moves the actuator setpoint toward the goal by at
most ``v_max * timestep`` (the servo's profile generator), and the position actuators
track it (gravity of the links is compensated, as a servo's integral term would).
One control tick (``wait_for_tick``) runs ``control_dt / timestep`` substeps.

Grip is the seed's: the feature's declared vertices are constrained to the gripper's
frame where they are at the moment of the grip (``connect`` equalities switched on);
release switches them off. Every tick is checked for MuJoCo warnings and non-finite
or runaway state: a diverged run raises :class:`~robodress.errors.SimulationError`.
"""

from __future__ import annotations

import logging
import time
from typing import Protocol

import mujoco
import numpy as np

from robodress.cloth.two_layer import TwoLayerMesh
from robodress.hal.base import Backend, ClothObservation, JointState
from robodress.hal.sim.camera import GarmentPaint, SimDepthCamera
from robodress.hal.sim.contacts import ClothContacts, cloth_contacts
from robodress.hal.sim.health import HealthMonitor
from robodress.hal.sim.scene import SimScene
from robodress.perception.markers import MarkerLayout

log = logging.getLogger(__name__)


class TickObserver(Protocol):
    """Something that watches the simulation once per tick (a video recorder, a viewer)."""

    def on_tick(self, model: mujoco.MjModel, data: mujoco.MjData) -> None: ...

    def close(self) -> None: ...


class SimBackend(Backend):
    """The MuJoCo twin behind the HAL.

    Args:
        scene: A built scene (:func:`robodress.hal.sim.build_scene`).
        realtime: Pace the ticks to the wall clock; False runs as fast as possible.
        video: An observer called every tick (e.g. :class:`~robodress.hal.sim.video.VideoRecorder`).
        speed_scale: See :class:`~robodress.hal.base.Backend`.
        lag_bound: See :class:`~robodress.hal.base.Backend`.

    Attributes:
        model: The scene's ``MjModel`` (shared with the scene).
        data: This backend's ``MjData`` (reset to the settled start state on connect).
        step_wall: Wall time of the last tick's ``mj_step`` calls [s].
    """

    name = "sim"

    def __init__(
        self,
        scene: SimScene,
        realtime: bool = False,
        video: TickObserver | None = None,
        speed_scale: float = 1.0,
        lag_bound: float | None = None,
    ) -> None:
        super().__init__(scene.rig, speed_scale, lag_bound)
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self.realtime = realtime
        self.video = video
        substeps = self.control_dt / self.model.opt.timestep
        self.substeps = max(1, int(round(substeps)))
        if abs(self.substeps - substeps) > 1e-6:
            log.warning(
                "control period %.4f s is not a multiple of the timestep %.4f s",
                self.control_dt,
                self.model.opt.timestep,
            )
        self._nq = self.rig.nq
        self._goal = scene.q_start.copy()
        self._v_step = self.limits.v_max * self.model.opt.timestep
        self._ramp = np.arange(1, self.substeps + 1, dtype=float)
        self._eq_data0 = self.model.eq_data.copy()
        self.step_wall = 0.0
        self._monitor = HealthMonitor(self.model, self.data, scene.vertex_qadr)
        self._wall0 = self._sim0 = 0.0
        self._late_logged = False
        self._two_layer: TwoLayerMesh | None = None

    # --- hooks ---------------------------------------------------------------------------
    def _connect(self) -> None:
        self.model.eq_data[:] = self._eq_data0
        self.scene.reset_data(self.data)
        self._goal = self.data.qpos[: self._nq].copy()
        self.data.ctrl[: self._nq] = self._goal
        self.gripped = {
            eff: feat
            for (eff, feat), ids in self.scene.grip_eq_ids.items()
            if np.all(self.data.eq_active[ids])
        }
        self._monitor = HealthMonitor(self.model, self.data, self.scene.vertex_qadr)
        self._wall0, self._sim0 = time.perf_counter(), float(self.data.time)

    def _close(self) -> None:
        if self.video is not None:
            self.video.close()

    def _read_state(self) -> JointState:
        d = self.data
        return JointState(d.qpos[: self._nq].copy(), d.qvel[: self._nq].copy(), float(d.time))

    def _write_positions(self, q: np.ndarray) -> None:
        self._goal = np.asarray(q, dtype=float).copy()

    def _wait_for_tick(self) -> float:
        m, d = self.model, self.data
        # The profile generator's setpoint for every substep of this tick, at once.
        ctrl0 = d.ctrl[: self._nq].copy()
        reach = self._ramp[:, None] * self._v_step
        setpoints = ctrl0 + np.clip(self._goal - ctrl0, -reach, reach)
        wall = 0.0
        for k in range(self.substeps):
            d.ctrl[: self._nq] = setpoints[k]
            t0 = time.perf_counter()
            mujoco.mj_step(m, d)
            wall += time.perf_counter() - t0
        self.step_wall = wall
        self._monitor.check()
        if self.realtime:
            self._pace()
        if self.video is not None:
            self.video.on_tick(m, d)
        return float(d.time)

    def _cloth_observation(self) -> ClothObservation:
        return ClothObservation(
            self.scene.vertices(self.data), self.scene.garment.faces, float(self.data.time), "sim"
        )

    def _grip(self, effector: str, feature: str) -> None:
        grip = self.scene.grip(effector, feature)
        ids = self.scene.grip_eq_ids[(effector, feature)]
        bid = self.scene.body_id(grip.body)
        R = self.data.xmat[bid].reshape(3, 3)
        p = self.data.xpos[bid]
        held = self.scene.vertices(self.data)[grip.vertices]
        self.model.eq_data[ids, 3:6] = (held - p) @ R
        self.data.eq_active[ids] = 1
        log.info("sim: %s grips %s (%d vertices)", effector, feature, len(ids))

    def _release(self, effector: str) -> None:
        for (eff, _), ids in self.scene.grip_eq_ids.items():
            if eff == effector:
                self.data.eq_active[ids] = 0
        if effector in self.gripped:  # the base class forgets the grip after this hook
            log.info("sim: %s releases", effector)

    def _safe_stop(self, q_hold: np.ndarray) -> None:
        self._goal = np.asarray(q_hold, dtype=float).copy()

    # --- twin extras ---------------------------------------------------------------------
    def cloth_contacts(self) -> ClothContacts:
        """The cloth's contacts and their forces at the current state (for metrics)."""
        self._require_connected()
        return cloth_contacts(self.model, self.data, self.scene.flex_id)

    def two_layer(self) -> tuple[TwoLayerMesh, np.ndarray]:
        """The two-layer mesh for alignment and its current positions (2n, 3) [m]."""
        if self._two_layer is None:
            self._two_layer = TwoLayerMesh.from_garment(self.scene.garment)
        return self._two_layer, self._two_layer.update(self.scene.vertices(self.data))

    def live_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Current garment vertices (n, 3) [m] and its edges (k, 2), for the piercing test."""
        return self.scene.vertices(self.data), self.scene.garment.edges

    def capsules_world(self) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
        """Limb capsules in the world frame now: the rig's, then the static body parts.

        Returns:
            (name, p0, p1, radius) each; the rig's are named by body, body parts by part.
        """
        out = []
        d = self.data
        for body, caps in self.rig.capsules.items():
            bid = self.scene.body_id(body)
            R, t = d.xmat[bid].reshape(3, 3), d.xpos[bid]
            out += [(body, R @ c.p0 + t, R @ c.p1 + t, c.radius) for c in caps]
        out += [(c.name, c.p0.copy(), c.p1.copy(), c.radius) for c in self.scene.body_capsules]
        return out

    def depth_camera(
        self,
        camera: str | None = None,
        width: int | None = None,
        height: int | None = None,
        mode: str = "auto",
        uint16: bool = False,
        markers: MarkerLayout | None = None,
        image_scale: int = 1,
    ) -> SimDepthCamera:
        """The scene's depth camera on this backend's live state (see :class:`SimDepthCamera`).

        Args:
            camera: Camera name (default: the scene's ``depth`` camera).
            width: Image width [px] (default: the scene's).
            height: Image height [px] (default: the scene's).
            mode: ``"auto"`` (GL when available), ``"gl"`` or ``"cpu"``.
            uint16: Depth as uint16 millimetres instead of float metres.
            markers: Dots on the garment (template vertex order): the frames then carry
                a colour image showing them (the CPU renderer only).
            image_scale: The colour image's pixels per depth pixel along a row.
        """
        p = self.scene.params
        paint = None
        if markers is not None:
            paint = GarmentPaint(
                self.scene.flex_id, self.scene.garment.vertices, markers, int(image_scale)
            )
        return SimDepthCamera(
            self.model,
            self.data,
            camera or self.scene.camera,
            width or p.camera_width,
            height or p.camera_height,
            mode=mode,
            uint16=uint16,
            paint=paint,
        )

    def _pace(self) -> None:
        target = self._wall0 + (float(self.data.time) - self._sim0)
        lag = target - time.perf_counter()
        if lag > 0:
            time.sleep(lag)
        elif lag < -0.1 and not self._late_logged:
            log.warning("sim: running %.2f s behind real time (the physics is too slow)", -lag)
            self._late_logged = True
