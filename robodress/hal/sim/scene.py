"""Assemble a twin scene: rig + garment flex + grip equalities + body parts, settled.

``build_scene(params)`` returns a :class:`SimScene`: the compiled model, the garment,
the declared grips (``connect`` equalities, one per gripped vertex, to the gripper's
body), the mannequin's landmarks and capsules (``assist``), and the settled start
state. The garment is placed so the held arc lies on the clamp's pad at the start
pose (see :mod:`robodress.hal.sim.placement`).
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from robodress.cloth import Garment, make_sleeve
from robodress.errors import SimulationError, UnknownNameError
from robodress.hal.sim import mjcf, placement
from robodress.hal.sim.mannequin import BodyCapsule, Mannequin
from robodress.hal.sim.params import SceneParams, edge_solref_for
from robodress.hal.sim.scenes import SceneLayout, layout
from robodress.hal.sim.settle import settle_key, settled_state
from robodress.model import MujocoKinematics, RigModel, load_rig


@dataclass
class SimScene:
    """A compiled twin scene and everything the backend and the controller need.

    Attributes:
        params: What was built.
        rig: The rig's kinematic model (its joints are the model's first ``rig.nq``).
        model: The compiled MuJoCo model (rig + garment + body parts).
        xml: The generated MJCF (the garment OBJ is the asset ``garment.obj``).
        obj: The garment OBJ's bytes.
        garment: The garment in its own frame (vertex order = flex order).
        q_start: Start pose [rad], shape (nq,).
        grips: Declared grips by (effector, feature).
        grip_eq_ids: Equality ids of each declared grip, by (effector, feature).
        flex_id: The garment's flex id.
        vertex_body_ids: Body id of each garment vertex, shape (n,).
        vertex_qadr: qpos addresses of each vertex's x, y, z slide, shape (n, 3).
        vertex_dofs: dof addresses of the same, shape (n, 3).
        settled: The settled start state (``mjSTATE_INTEGRATION``).
        mannequin: The static mannequin (``assist``), or None.
        body_points: The mannequin's landmarks (``shoulder``, ``elbow``, ``wrist``,
            ``hand_tip``) [m], empty without a mannequin.
        body_capsules: The static body parts' capsules (world frame).
        camera: Name of the scene's depth camera.
    """

    params: SceneParams
    rig: RigModel
    model: mujoco.MjModel
    xml: str
    obj: bytes
    garment: Garment
    q_start: np.ndarray
    grips: dict[tuple[str, str], mjcf.GripEqualities]
    grip_eq_ids: dict[tuple[str, str], np.ndarray]
    flex_id: int
    vertex_body_ids: np.ndarray
    vertex_qadr: np.ndarray
    vertex_dofs: np.ndarray
    settled: np.ndarray
    mannequin: Mannequin | None = None
    body_points: dict[str, np.ndarray] = field(default_factory=dict)
    body_capsules: list[BodyCapsule] = field(default_factory=list)
    camera: str = mjcf.DEPTH_CAMERA

    @property
    def grip_vertices(self) -> dict[tuple[str, str], np.ndarray]:
        """Garment vertex indices of each declared grip, by (effector, feature)."""
        return {k: g.vertices.copy() for k, g in self.grips.items()}

    def make_data(self) -> mujoco.MjData:
        """Fresh data at the settled start state (time 0)."""
        data = mujoco.MjData(self.model)
        self.reset_data(data)
        return data

    def reset_data(self, data: mujoco.MjData) -> None:
        """Load the settled start state into ``data``."""
        mujoco.mj_resetData(self.model, data)
        mujoco.mj_setState(self.model, data, self.settled, mujoco.mjtState.mjSTATE_INTEGRATION)
        data.time = 0.0
        mujoco.mj_forward(self.model, data)

    def vertices(self, data: mujoco.MjData) -> np.ndarray:
        """Current garment vertex positions in the world [m], shape (n, 3), from ``qpos``."""
        return self.model.body_pos[self.vertex_body_ids] + data.qpos[self.vertex_qadr]

    def body_id(self, name: str) -> int:
        """Id of a body of the scene model by name."""
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise UnknownNameError("body", name, self.rig.capsules)
        return int(bid)

    def grip(self, effector: str, feature: str) -> mjcf.GripEqualities:
        """The declared grip, or an error listing the declared ones."""
        try:
            return self.grips[(effector, feature)]
        except KeyError:
            names = [f"{e}:{f}" for e, f in self.grips]
            raise UnknownNameError("grip", f"{effector}:{feature}", names) from None


def scene_garment(params: SceneParams) -> Garment:
    """The garment a scene builds from its parameters (a sleeve of their size and resolution)."""
    return make_sleeve(
        params.radius,
        params.length,
        n_vertices=params.n_vertices,
        interior_depth=params.interior_depth,
    )


def build_scene(
    params: SceneParams | Mapping[str, Any] | None = None,
    *,
    garment: Garment | None = None,
    rig: RigModel | None = None,
    extra_grips: Mapping[tuple[str, str], np.ndarray] | None = None,
) -> SimScene:
    """Build, compile and settle a twin scene.

    Args:
        params: Scene parameters (a mapping is read with :meth:`SceneParams.from_mapping`).
        garment: The garment (default: ``make_sleeve`` with the params' size and resolution).
            It needs the feature the scene holds (``armhole``).
        rig: The rig (default: the reference rig).
        extra_grips: More grips to declare (inactive at the start), by (effector,
            feature): garment vertex indices. Equalities must exist at compile time.

    Raises:
        ConfigError: Bad parameters. SimulationError: The scene does not compile or settle.
    """
    if params is None:
        params = SceneParams()
    elif not isinstance(params, SceneParams):
        params = SceneParams.from_mapping(params)
    rig = load_rig() if rig is None else rig
    lay = layout(params.scene)
    if garment is None:
        garment = scene_garment(params)
    q_start = lay.q_start if params.q_start is None else np.asarray(params.q_start, float)
    if q_start.shape != (rig.nq,):
        raise SimulationError(f"q_start must have shape ({rig.nq},), got {q_start.shape}")
    q_start = rig.clip_to_limits(q_start)

    held, R_wg, t_wg = _held_grip(rig, lay, garment, params, q_start)
    grips = {(held.effector, held.feature): held}
    for (eff, feat), verts in (extra_grips or {}).items():
        body = rig.effector(eff).body
        v = np.asarray(verts, dtype=np.int64).reshape(-1)
        grips[(eff, feat)] = mjcf.GripEqualities(eff, feat, body, v, False, np.zeros((len(v), 3)))

    mannequin = None
    capsules: list[BodyCapsule] = []
    spec = mjcf.rig_spec(rig.path, params.timestep)
    if lay.has_mannequin:
        mannequin = Mannequin.from_mapping(params.mannequin)
        capsules = mannequin.capsules()
        mjcf.add_body_parts(spec, capsules, params.friction)
    mjcf.add_camera(spec, lay.camera_pos, lay.camera_target, params.camera_fovy_deg)
    _ensure_offscreen_size(spec, params)
    obj = _obj_bytes(garment)
    flex = mjcf.FlexSpec(
        obj,
        t_wg,
        placement.quat_from_matrix(R_wg),
        params.mass,
        params.flex_radius,
        params.friction,
        edge_solref_for(params.edge_solref, garment.mean_edge_length, params.edge_reference_length),
        params.self_collision,
    )
    xml = mjcf.scene_xml(spec, flex, list(grips.values()))
    try:
        model = mjcf.compile_scene(xml, obj)
    except ValueError as exc:
        raise SimulationError(f"the {params.scene} scene does not compile: {exc}") from None
    mjcf.check_rig_prefix(model, rig)
    grip_ids = mjcf.set_grip_anchors(model, grips)
    flex_id, vbody, qadr, dofs = mjcf.flex_indices(model, garment.n_vertices)
    model.dof_damping[dofs.reshape(-1)] = params.vertex_damping  # light air damping
    key = settle_key(
        xml,
        obj,
        model.eq_data,
        q_start,
        params.settle_time,
        params.settle_damping,
        params.vertex_damping,
    )
    state = settled_state(
        model,
        key,
        q_start,
        params.settle_time,
        params.settle_damping,
        dofs.reshape(-1),
        qadr,
        use_disk=params.cache,
    )
    return SimScene(
        params=params,
        rig=rig,
        model=model,
        xml=xml,
        obj=obj,
        garment=garment,
        q_start=q_start,
        grips=grips,
        grip_eq_ids=grip_ids,
        flex_id=flex_id,
        vertex_body_ids=vbody,
        vertex_qadr=qadr,
        vertex_dofs=dofs,
        settled=state,
        mannequin=mannequin,
        body_points=mannequin.points() if mannequin else {},
        body_capsules=capsules,
    )


def _held_grip(
    rig: RigModel, lay: SceneLayout, garment: Garment, params: SceneParams, q_start: np.ndarray
) -> tuple[mjcf.GripEqualities, np.ndarray, np.ndarray]:
    """The start grip on the pad and the garment pose (R_world_garment, t_world_garment)."""
    eff = rig.effector(lay.effector)
    kin = MujocoKinematics(rig)
    site = kin.site_pose(q_start, eff.name)
    body = kin.body_pose(q_start, eff.body)
    R_s = site.R_world_site
    pad_axis, tip = R_s[:, 1], -R_s[:, 2]
    grip_point = site.p_world + tip * lay.grip_offset
    tilt = np.radians(lay.tilt_deg if params.tilt_deg is None else params.tilt_deg)
    in_plane = lay.arc_in_pad_plane if params.arc_in_pad_plane is None else params.arc_in_pad_plane
    if in_plane:
        up, normal = placement.pad_plane_frame(pad_axis, tip, tilt)
    else:
        up, normal = placement.pad_pose_frame(pad_axis, lay.opening_toward, tilt)
    R_wg = placement.garment_rotation(lay.center_dir_local, up, normal)
    verts = garment.arc(lay.feature, lay.center_dir_local, params.grip_arc_deg)
    loop = garment.feature(lay.feature).loop
    center_local = garment.vertices[loop].mean(axis=0)
    rim_radius = float(np.mean(np.linalg.norm(garment.vertices[loop] - center_local, axis=1)))
    c = np.asarray(lay.center_dir_local, float)
    mid_local = center_local + rim_radius * c / np.linalg.norm(c)
    t_wg = grip_point - R_wg @ mid_local
    # The seed's grip: the held vertices keep their place in the gripper's frame (the
    # arc keeps its rest curvature, its chord along the pad, centred on it).
    arc_world = garment.vertices[verts] @ R_wg.T + t_wg
    anchors = (arc_world - body.p_world) @ body.R_world_site
    grip = mjcf.GripEqualities(lay.effector, lay.feature, eff.body, verts, True, anchors)
    return grip, R_wg, t_wg


def _obj_bytes(garment: Garment) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        obj, meta = Path(tmp) / "garment.obj", Path(tmp) / "garment.json"
        garment.to_files(obj, meta)
        return obj.read_bytes()


def _ensure_offscreen_size(spec: mujoco.MjSpec, params: SceneParams) -> None:
    vis = spec.visual.global_
    vis.offwidth = max(int(vis.offwidth), params.camera_width)
    vis.offheight = max(int(vis.offheight), params.camera_height)
