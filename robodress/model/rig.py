"""Read a rig MJCF into a :class:`RigModel`.

The MJCF is the one source of truth: joints and their ranges, speed and
acceleration limits (joint ``user`` = ``"v_max a_max"``), servo models
(``<text name="servo:JOINT">``), gripper joints (``<text name="gripper:JOINT"
data="EFFECTOR">``), end effectors (sites of class ``effector``; a sibling site
``<name>_tip`` gives the centre-to-tip axis), limb capsules (geoms of class
``collision``) and collision spheres (geoms of class ``sphere``). The project
README describes these conventions for users who write their own rig.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from robodress.errors import ModelError, UnknownNameError

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_RIG_PATH = REPO_ROOT / "sim" / "reference_rig" / "scene.xml"

# MuJoCo keeps a geom's or site's group, not its class, after compiling: the rig's classes
# set these groups, and robodress reads them.
COLLISION_GEOM_GROUP = 1
SPHERE_GROUP = 3
EFFECTOR_SITE_GROUP = 4

_SUPPORTED_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


@dataclass(frozen=True)
class Joint:
    """One actuated joint of the rig.

    Attributes:
        name: MJCF joint name (also the actuator's and the servo's name).
        index: Position in the rig's joint vector q.
        qpos_adr: Address in MuJoCo's ``qpos``.
        lower: Lower limit [rad].
        upper: Upper limit [rad].
        v_max: Speed limit [rad/s].
        a_max: Acceleration limit [rad/s^2].
        servo: Dynamixel model name, e.g. ``XM430-W350`` (empty if not given).
        gripper_of: The effector this joint opens and closes, or None for an arm joint.
        body: Name of the body the joint moves.
    """

    name: str
    index: int
    qpos_adr: int
    lower: float
    upper: float
    v_max: float
    a_max: float
    servo: str
    gripper_of: str | None
    body: str


@dataclass(frozen=True)
class Effector:
    """An end effector: a site of class ``effector``.

    Attributes:
        name: Site name.
        body: Body carrying the site.
        parent_joint: The last joint on the chain to the site (the seed's "parent joint").
        chain: Indices (into q) of the arm joints that move the site, root first.
        tip_site: Site marking the effector's tip, or None (then the site's z axis is used).
        gripper_joint: Index of the joint that opens and closes this effector, or None.
    """

    name: str
    body: str
    parent_joint: str
    chain: tuple[int, ...]
    tip_site: str | None
    gripper_joint: int | None


@dataclass(frozen=True)
class Capsule:
    """A limb capsule (what the cloth touches), in its body's frame.

    A sphere geom is a capsule with ``p0 == p1``.
    """

    name: str
    body: str
    p0: np.ndarray
    p1: np.ndarray
    radius: float


@dataclass(frozen=True)
class SphereSet:
    """The collision spheres of the rig.

    Attributes:
        geom_ids: MuJoCo geom ids, shape (ns,).
        body_ids: MuJoCo body id of each sphere, shape (ns,).
        local_centers: Centres in their body frame [m], shape (ns, 3).
        radii: Radii [m], shape (ns,).
        pairs: Sphere index pairs to check, shape (np, 2), i < j.
    """

    geom_ids: np.ndarray
    body_ids: np.ndarray
    local_centers: np.ndarray
    radii: np.ndarray
    pairs: np.ndarray

    def pairs_involving(self, sphere_mask: np.ndarray) -> np.ndarray:
        """Rows of :attr:`pairs` with at least one sphere where ``sphere_mask`` is True."""
        keep = sphere_mask[self.pairs[:, 0]] | sphere_mask[self.pairs[:, 1]]
        return self.pairs[keep]


@dataclass
class RigModel:
    """Everything robodress knows about a rig, read from its MJCF.

    Attributes:
        path: The MJCF file.
        mj_model: The compiled MuJoCo model (also used for numeric FK).
        joints: Actuated joints in q order (MuJoCo joint order).
        effectors: End effectors by name.
        capsules: Limb capsules by body name.
        spheres: Collision spheres and the pairs to check.
        control_rate_hz: Control rate [Hz].
        home: The ``home`` keyframe as a joint vector, shape (nq,).
    """

    path: Path
    mj_model: mujoco.MjModel
    joints: list[Joint]
    effectors: dict[str, Effector]
    capsules: dict[str, list[Capsule]]
    spheres: SphereSet
    control_rate_hz: float
    home: np.ndarray
    _joint_index: dict[str, int] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._joint_index = {j.name: j.index for j in self.joints}

    @property
    def nq(self) -> int:
        """Number of joints in q."""
        return len(self.joints)

    @property
    def control_dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate_hz

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @cached_property
    def q_min(self) -> np.ndarray:
        """Lower joint limits [rad], shape (nq,)."""
        return np.array([j.lower for j in self.joints])

    @cached_property
    def q_max(self) -> np.ndarray:
        """Upper joint limits [rad], shape (nq,)."""
        return np.array([j.upper for j in self.joints])

    @cached_property
    def v_max(self) -> np.ndarray:
        """Speed limits [rad/s], shape (nq,)."""
        return np.array([j.v_max for j in self.joints])

    @cached_property
    def a_max(self) -> np.ndarray:
        """Acceleration limits [rad/s^2], shape (nq,)."""
        return np.array([j.a_max for j in self.joints])

    @cached_property
    def arm_joint_indices(self) -> np.ndarray:
        """Indices of joints that are not grippers (what the IK and planner move)."""
        return np.array([j.index for j in self.joints if j.gripper_of is None], dtype=int)

    def joint_index(self, name: str) -> int:
        """Index of a joint in q, by name."""
        try:
            return self._joint_index[name]
        except KeyError:
            raise UnknownNameError("joint", name, self._joint_index) from None

    def effector(self, name: str) -> Effector:
        """An effector by name, with the available ones listed on error."""
        try:
            return self.effectors[name]
        except KeyError:
            raise UnknownNameError("effector", name, self.effectors) from None

    def body_id(self, name: str) -> int:
        bid = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            names = [self.mj_model.body(i).name for i in range(self.mj_model.nbody)]
            raise UnknownNameError("body", name, names)
        return bid

    def joint_body_chain(self, effector: str) -> list[str]:
        """Names of the bodies from the arm's root to the effector's body that carry spheres."""
        eff = self.effector(effector)
        m = self.mj_model
        chain = []
        b = self.body_id(eff.body)
        while b > 0:
            chain.append(m.body(b).name)
            b = int(m.body_parentid[b])
        return [n for n in reversed(chain) if self.body_id(n) in set(self.spheres.body_ids)]

    def clip_to_limits(self, q: np.ndarray) -> np.ndarray:
        """Clip q into the joint limits (no speed rule: see :mod:`robodress.safety`)."""
        return np.clip(q, self.q_min, self.q_max)

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A joint vector drawn uniformly within the joint limits."""
        return rng.uniform(self.q_min, self.q_max)


def load_rig(path: str | Path | None = None) -> RigModel:
    """Load a rig MJCF (the reference rig's scene when ``path`` is None).

    Raises:
        ModelError: The file is missing, does not compile, or breaks a convention;
            the message names the file and the element at fault.
    """
    path = DEFAULT_RIG_PATH if path is None else Path(path)
    if not path.is_file():
        raise ModelError(path, None, "no such rig file")
    try:
        mj_model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:  # MuJoCo reports XML and compile errors as ValueError
        detail = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        detail = detail or "compile error"
        raise ModelError(path, None, f"MuJoCo cannot compile it: {detail}") from None
    return rig_from_mjmodel(mj_model, path)


def rig_from_mjmodel(m: mujoco.MjModel, path: Path | str = "<model>") -> RigModel:
    """Build a :class:`RigModel` from a compiled model (used for inline test MJCF too)."""
    path = Path(path)
    texts = _custom_texts(m)
    joints = _read_joints(m, path, texts)
    by_name = {j.name: j for j in joints}
    effectors = _read_effectors(m, path, joints, by_name)
    capsules = _read_capsules(m)
    spheres = _read_spheres(m, path)
    rate = _custom_numeric(m, "control_rate_hz", 50.0)
    home = _home(m, joints)
    rig = RigModel(path, m, joints, effectors, capsules, spheres, rate, home)
    pairs = candidate_pairs(m, spheres)
    pairs = drop_always_overlapping(rig, spheres, pairs, np.random.default_rng(0))
    object.__setattr__(spheres, "pairs", pairs)
    return rig


def _custom_texts(m: mujoco.MjModel) -> dict[str, str]:
    out = {}
    for i in range(m.ntext):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_TEXT, i)
        adr, size = int(m.text_adr[i]), int(m.text_size[i])
        out[name] = bytes(m.text_data[adr : adr + size]).rstrip(b"\0").decode()
    return out


def _custom_numeric(m: mujoco.MjModel, name: str, default: float) -> float:
    nid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    return default if nid < 0 else float(m.numeric_data[m.numeric_adr[nid]])


def _read_joints(m: mujoco.MjModel, path: Path, texts: dict[str, str]) -> list[Joint]:
    if m.nuser_jnt < 2:
        raise ModelError(path, "size.nuser_jnt", 'must be 2: joint user="v_max a_max"')
    joints = []
    for j in range(m.njnt):
        name = m.joint(j).name
        if int(m.jnt_type[j]) not in _SUPPORTED_JOINTS:
            raise ModelError(path, f"joint[{name or j}]", "only hinge and slide joints")
        if not m.jnt_limited[j]:
            raise ModelError(path, f"joint[{name}].range", "every joint needs a range")
        v_max, a_max = (float(x) for x in m.jnt_user[j, :2])
        if not (v_max > 0 and a_max > 0):
            raise ModelError(path, f"joint[{name}].user", "v_max and a_max must be > 0")
        lo, hi = (float(x) for x in m.jnt_range[j])
        joints.append(
            Joint(
                name=name,
                index=len(joints),
                qpos_adr=int(m.jnt_qposadr[j]),
                lower=lo,
                upper=hi,
                v_max=v_max,
                a_max=a_max,
                servo=texts.get(f"servo:{name}", ""),
                gripper_of=texts.get(f"gripper:{name}"),
                body=m.body(m.jnt_bodyid[j]).name,
            )
        )
    if [j.qpos_adr for j in joints] != list(range(m.nq)):
        raise ModelError(path, "worldbody", "a rig has one qpos per joint and a fixed base")
    return joints


def _read_effectors(
    m: mujoco.MjModel, path: Path, joints: list[Joint], by_name: dict[str, Joint]
) -> dict[str, Effector]:
    site_names = {m.site(i).name for i in range(m.nsite)}
    effectors = {}
    for s in range(m.nsite):
        name = m.site(s).name
        if m.site_group[s] != EFFECTOR_SITE_GROUP or name.endswith("_tip"):
            continue
        body = int(m.site_bodyid[s])
        chain = []
        b = body
        while b > 0:
            for j in reversed(range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])):
                if joints[j].gripper_of is None:
                    chain.append(j)
            b = int(m.body_parentid[b])
        if not chain:
            raise ModelError(path, f"site[{name}]", "an effector must be moved by a joint")
        chain.reverse()
        grippers = [j.index for j in joints if j.gripper_of == name]
        effectors[name] = Effector(
            name=name,
            body=m.body(body).name,
            parent_joint=joints[chain[-1]].name,
            chain=tuple(chain),
            tip_site=f"{name}_tip" if f"{name}_tip" in site_names else None,
            gripper_joint=grippers[0] if grippers else None,
        )
    for j in joints:
        if j.gripper_of is not None and j.gripper_of not in effectors:
            raise ModelError(
                path, f"custom.text[gripper:{j.name}]", "names no effector", choices=effectors
            )
    return effectors


def _geom_class_is(m: mujoco.MjModel, g: int, group: int) -> bool:
    return int(m.geom_group[g]) == group


def _read_capsules(m: mujoco.MjModel) -> dict[str, list[Capsule]]:
    out: dict[str, list[Capsule]] = {}
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == 0 or not _geom_class_is(m, g, COLLISION_GEOM_GROUP):
            continue
        gtype = m.geom_type[g]
        body = m.body(m.geom_bodyid[g]).name
        pos = m.geom_pos[g].copy()
        if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, m.geom_quat[g])
            axis = rot.reshape(3, 3)[:, 2] * m.geom_size[g, 1]
            cap = Capsule(m.geom(g).name, body, pos - axis, pos + axis, float(m.geom_size[g, 0]))
        elif gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
            cap = Capsule(m.geom(g).name, body, pos, pos.copy(), float(m.geom_size[g, 0]))
        else:
            continue
        out.setdefault(body, []).append(cap)
    return out


def _read_spheres(m: mujoco.MjModel, path: Path) -> SphereSet:
    ids = [
        g
        for g in range(m.ngeom)
        if _geom_class_is(m, g, SPHERE_GROUP) and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
    ]
    if not ids:
        raise ModelError(path, "geom.class=sphere", "the rig has no collision spheres (group 3)")
    ids_arr = np.array(ids, dtype=int)
    return SphereSet(
        geom_ids=ids_arr,
        body_ids=m.geom_bodyid[ids_arr].astype(int),
        local_centers=m.geom_pos[ids_arr].copy(),
        radii=m.geom_size[ids_arr, 0].copy(),
        pairs=np.zeros((0, 2), dtype=int),
    )


def rigid_group(m: mujoco.MjModel, body: int) -> int:
    """The body that a jointless body is welded to (itself when it has joints)."""
    while body > 0 and m.body_jntnum[body] == 0:
        body = int(m.body_parentid[body])
    return body


def candidate_pairs(m: mujoco.MjModel, spheres: SphereSet) -> np.ndarray:
    """Sphere pairs on different, non-adjacent rigid bodies."""
    groups = np.array([rigid_group(m, b) for b in spheres.body_ids])
    parent = {int(g): rigid_group(m, int(m.body_parentid[g])) if g > 0 else -1 for g in set(groups)}
    pairs = []
    n = len(groups)
    for i in range(n):
        for j in range(i + 1, n):
            gi, gj = int(groups[i]), int(groups[j])
            if gi == gj or parent[gi] == gj or parent[gj] == gi:
                continue
            pairs.append((i, j))
    return np.array(pairs, dtype=int).reshape(-1, 2)


def drop_always_overlapping(
    rig: RigModel,
    spheres: SphereSet,
    pairs: np.ndarray,
    rng: np.random.Generator,
    samples: int = 1000,
) -> np.ndarray:
    """Remove pairs that overlap in every sampled configuration (they could never be separated)."""
    if len(pairs) == 0:
        return pairs
    from robodress.model.kinematics import MujocoKinematics

    kin = MujocoKinematics(rig)
    ever_free = np.zeros(len(pairs), dtype=bool)
    reach = spheres.radii[pairs[:, 0]] + spheres.radii[pairs[:, 1]]
    for _ in range(samples):
        c = kin.sphere_centers(rig.random_configuration(rng))
        dist = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
        ever_free |= dist >= reach
        if ever_free.all():
            break
    return pairs[ever_free]


def _home(m: mujoco.MjModel, joints: list[Joint]) -> np.ndarray:
    kid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    if kid < 0:
        return np.clip(np.zeros(m.nq), [j.lower for j in joints], [j.upper for j in joints])
    return m.key_qpos[kid].copy()
