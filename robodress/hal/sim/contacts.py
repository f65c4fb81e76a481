"""Contact forces between the cloth and the bodies it touches (for metrics).

Units: forces [N], positions [m], world frame. The normal force is what a force
limit (e.g. the 2 N "gentle" condition of Kapusta et al.) is compared with.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np


@dataclass(frozen=True)
class ClothContacts:
    """The cloth's contacts at one instant.

    Attributes:
        count: Number of cloth-geom contacts.
        total_normal: Sum of the normal forces [N].
        max_normal: Largest single normal force [N].
        per_body: Summed normal force by the touched body's name [N] (static body parts
            are reported by geom name, e.g. ``body:forearm``).
        points: Contact positions [m], shape (count, 3).
        forces: Contact forces in the world frame (on the cloth) [N], shape (count, 3).
    """

    count: int
    total_normal: float
    max_normal: float
    per_body: dict[str, float] = field(default_factory=dict)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    forces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def _local_forces(model: mujoco.MjModel, data: mujoco.MjData, idx: np.ndarray) -> np.ndarray:
    """Contact forces in each contact's frame (normal, tangent, tangent) [N], shape (k, 3)."""
    out = np.zeros((len(idx), 3))
    adr = np.asarray(data.contact.efc_address)[idx]
    dim = np.asarray(data.contact.dim)[idx]
    if model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC:
        # elliptic cones: the rows are the force components themselves
        ok = adr >= 0
        for k in range(min(3, int(dim.max(initial=1)))):
            use = ok & (dim > k)
            out[use, k] = data.efc_force[adr[use] + k]
        return out
    wrench = np.zeros(6)
    for k, i in enumerate(idx):
        mujoco.mj_contactForce(model, data, int(i), wrench)
        out[k] = wrench[:3]
    return out


def cloth_contacts(model: mujoco.MjModel, data: mujoco.MjData, flex_id: int) -> ClothContacts:
    """Contacts between flex ``flex_id`` and geoms, with their forces (after a step)."""
    n = int(data.ncon)
    if n == 0:
        return ClothContacts(0, 0.0, 0.0)
    con = data.contact
    flex = np.asarray(con.flex[:n])
    geom = np.asarray(con.geom[:n])
    is_cloth = ((flex[:, 0] == flex_id) & (geom[:, 1] >= 0)) | (
        (flex[:, 1] == flex_id) & (geom[:, 0] >= 0)
    )
    idx = np.flatnonzero(is_cloth)
    if len(idx) == 0:
        return ClothContacts(0, 0.0, 0.0)
    local = _local_forces(model, data, idx)
    frames = np.asarray(con.frame[:n]).reshape(n, 3, 3)[idx]
    # the frame's rows are the normal and tangents; the force acts on the second object
    f_world = np.einsum("kji,kj->ki", frames, local)
    cloth_first = flex[idx, 0] == flex_id
    forces = np.where(cloth_first[:, None], -f_world, f_world)
    normals = local[:, 0]
    other = np.where(cloth_first, geom[idx, 1], geom[idx, 0])
    per_body: dict[str, float] = {}
    for g in np.unique(other):
        body = int(model.geom_bodyid[g])
        name = model.body(body).name if body > 0 else model.geom(int(g)).name
        per_body[name] = per_body.get(name, 0.0) + float(normals[other == g].sum())
    return ClothContacts(
        count=len(idx),
        total_normal=float(normals.sum()),
        max_normal=float(normals.max()),
        per_body=per_body,
        points=np.asarray(con.pos[:n])[idx].copy(),
        forces=forces,
    )
