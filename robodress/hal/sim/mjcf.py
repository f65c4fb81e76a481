"""Generate the twin's MJCF: the rig, the garment as a flex, grip equalities, body parts.

The rig is read with ``MjSpec`` (includes resolved) and given gravity compensation of
its links (the servos' integral action holds the arm's weight); static body parts and
the depth camera are added with ``MjSpec``; the garment's ``flexcomp type="mesh"`` and
the ``connect`` equalities (which name the flex's vertex bodies) are inserted as MJCF
text, because ``flexcomp`` exists only in MJCF. The garment's OBJ is passed to MuJoCo
as an in-memory asset.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from robodress.errors import SimulationError
from robodress.hal.sim.mannequin import BodyCapsule
from robodress.model import RigModel

FLEX_NAME = "garment"
GARMENT_ASSET = "garment.obj"
DEPTH_CAMERA = "depth"
#: Cloth collides with geoms whose conaffinity has this bit (the rig's "collision" class).
CLOTH_CONTYPE = 4
#: A static body part: the cloth touches it (4) and so do the rig's spheres (2).
BODY_PART_CONTYPE, BODY_PART_CONAFFINITY = 2, 6
BODY_PART_GROUP = 1


@dataclass(frozen=True)
class GripEqualities:
    """The ``connect`` equalities of one declared grip.

    Attributes:
        effector: Effector name (a site of the rig).
        feature: Garment feature name.
        body: The gripper body the vertices are connected to.
        vertices: Garment vertex indices, shape (k,).
        active: Whether the grip holds at the start.
        anchors: Where each vertex sits in the gripper body's frame at the start [m],
            shape (k, 3); used when ``active``.
    """

    effector: str
    feature: str
    body: str
    vertices: np.ndarray
    active: bool
    anchors: np.ndarray

    def names(self) -> list[str]:
        """The equality names, one per vertex."""
        return [f"grip:{self.effector}:{self.feature}:{int(v)}" for v in self.vertices]


@dataclass(frozen=True)
class FlexSpec:
    """The garment as a flex: mesh, placement and material.

    Attributes:
        obj: The OBJ file's bytes (vertex order = garment order).
        pos: Placement of the garment frame in the world [m], shape (3,).
        quat: Its orientation (w, x, y, z), shape (4,).
        mass: Total mass [kg].
        radius: Contact thickness [m].
        friction: Sliding friction.
        edge_solref: Edge equality time constant [s].
        self_collision: Cloth-cloth contact.
    """

    obj: bytes
    pos: np.ndarray
    quat: np.ndarray
    mass: float
    radius: float
    friction: float
    edge_solref: float
    self_collision: bool


def _fmt(values: np.ndarray | list[float] | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.asarray(values, dtype=float).reshape(-1))


def look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MuJoCo camera ``xyaxes`` looking from ``pos`` at ``target`` with world z up. Shape (6,)."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(-f, x)
    return np.concatenate([x, y])


def rig_spec(rig_path: Path, timestep: float) -> mujoco.MjSpec:
    """The rig's scene as a spec: gravity-compensated links, the timestep, elliptic cones."""
    spec = mujoco.MjSpec.from_file(str(rig_path))
    spec.option.timestep = timestep
    # Elliptic friction cones: CG converges in about half the iterations it needs with
    # pyramids once the arm is in the sleeve (which then hit the 100-iteration cap).
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    for body in spec.bodies:
        if body.name and body.name != "world":
            body.gravcomp = 1.0
    return spec


def add_body_parts(spec: mujoco.MjSpec, capsules: list[BodyCapsule], friction: float) -> None:
    """Add static capsules and spheres (the body being dressed) to the world body."""
    for cap in capsules:
        g = spec.worldbody.add_geom()
        g.name = f"body:{cap.name}"
        if np.allclose(cap.p0, cap.p1):
            g.type = mujoco.mjtGeom.mjGEOM_SPHERE
            g.pos = np.asarray(cap.p0, float)
            g.size = [cap.radius, 0, 0]
        else:
            g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
            g.fromto = np.concatenate([cap.p0, cap.p1]).astype(float)
            g.size = [cap.radius, 0, 0]
        g.contype, g.conaffinity = BODY_PART_CONTYPE, BODY_PART_CONAFFINITY
        g.group = BODY_PART_GROUP
        g.friction = [friction, 0.005, 0.0001]
        g.rgba = [0.85, 0.7, 0.6, 1.0]


def add_camera(spec: mujoco.MjSpec, pos: np.ndarray, target: np.ndarray, fovy_deg: float) -> None:
    """Add the fixed depth camera looking from ``pos`` at ``target``."""
    cam = spec.worldbody.add_camera()
    cam.name = DEPTH_CAMERA
    cam.pos = np.asarray(pos, float)
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = look_at_xyaxes(pos, target)
    cam.fovy = fovy_deg


def scene_xml(spec: mujoco.MjSpec, flex: FlexSpec, grips: list[GripEqualities]) -> str:
    """The complete MJCF text: the spec plus the garment flexcomp and the grip equalities."""
    root = ET.fromstring(spec.to_xml())
    world = root.find("worldbody")
    if world is None:
        raise SimulationError("the rig's MJCF has no worldbody")
    fc = ET.SubElement(
        world,
        "flexcomp",
        name=FLEX_NAME,
        type="mesh",
        file=GARMENT_ASSET,
        dim="2",
        radius=f"{flex.radius:.9g}",
        mass=f"{flex.mass:.9g}",
        pos=_fmt(flex.pos),
        quat=_fmt(flex.quat),
        rgba="0.3 0.55 0.85 1",
    )
    ET.SubElement(fc, "edge", equality="true", solref=f"{flex.edge_solref:.9g} 1")
    # priority 1: the cloth's friction and softness win over the geoms' own values.
    ET.SubElement(
        fc,
        "contact",
        contype=str(CLOTH_CONTYPE),
        conaffinity=str(CLOTH_CONTYPE if flex.self_collision else 0),
        condim="3",
        priority="1",
        friction=f"{flex.friction:.9g} 0.005 0.0001",
        selfcollide="auto" if flex.self_collision else "none",
    )
    if grips:
        eq = root.find("equality")
        if eq is None:
            eq = ET.SubElement(root, "equality")
        for grip in grips:
            for name, v in zip(grip.names(), grip.vertices):
                ET.SubElement(
                    eq,
                    "connect",
                    name=name,
                    body1=f"{FLEX_NAME}_{int(v)}",
                    body2=grip.body,
                    anchor="0 0 0",
                    active="true" if grip.active else "false",
                    solref="0.004 1",
                )
    return ET.tostring(root, encoding="unicode")


def compile_scene(xml: str, obj: bytes) -> mujoco.MjModel:
    """Compile the generated MJCF with the garment OBJ as an in-memory asset."""
    return mujoco.MjModel.from_xml_string(xml, {GARMENT_ASSET: obj})


def check_rig_prefix(model: mujoco.MjModel, rig: RigModel) -> None:
    """Raise unless the model's first joints and actuators are the rig's, in q order."""
    names = [model.joint(i).name for i in range(rig.nq)]
    acts = [model.actuator(i).name for i in range(min(model.nu, rig.nq))]
    if names != rig.joint_names or acts != rig.joint_names:
        raise SimulationError(
            "the scene's first joints and actuators must be the rig's, in order: "
            f"joints {names}, actuators {acts}, rig {rig.joint_names}"
        )


def set_grip_anchors(
    model: mujoco.MjModel, grips: dict[tuple[str, str], GripEqualities]
) -> dict[tuple[str, str], np.ndarray]:
    """Equality ids of each grip; the active grips get their start anchors (body2 frame)."""
    ids = {}
    for key, grip in grips.items():
        eq = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, n) for n in grip.names()]
        )
        if np.any(eq < 0):
            raise SimulationError(f"grip {key} equalities missing from the compiled scene")
        model.eq_data[eq, 0:3] = 0.0
        if grip.active:
            model.eq_data[eq, 3:6] = grip.anchors
        ids[key] = eq
    return ids


def flex_indices(
    model: mujoco.MjModel, n_vertices: int
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Flex id, vertex body ids (n,), and qpos and dof addresses (n, 3) of the garment."""
    fid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, FLEX_NAME)
    adr, num = int(model.flex_vertadr[fid]), int(model.flex_vertnum[fid])
    if num != n_vertices:
        raise SimulationError(f"the flex has {num} vertices, the garment {n_vertices}")
    vbody = model.flex_vertbodyid[adr : adr + num].astype(np.int64)
    jnt = model.body_jntadr[vbody]
    if np.any(model.body_jntnum[vbody] != 3) or np.any(jnt < 0):
        raise SimulationError("every garment vertex must be a body with three slide joints")
    axes = model.jnt_axis[jnt[:, None] + np.arange(3)]
    if np.any(model.body_parentid[vbody] != 0) or not np.allclose(axes, np.eye(3)):
        raise SimulationError("garment vertex bodies must hang from the world on x, y, z slides")
    qadr = model.jnt_qposadr[jnt][:, None] + np.arange(3)
    dofs = model.jnt_dofadr[jnt][:, None] + np.arange(3)
    return int(fid), vbody, qadr.astype(np.int64), dofs.astype(np.int64)
