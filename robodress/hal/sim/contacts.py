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
    wrench = np.zeros(6)
    normals = np.zeros(len(idx))
    forces = np.zeros((len(idx), 3))
    per_body: dict[str, float] = {}
    frames = np.asarray(con.frame[:n]).reshape(n, 3, 3)
    for k, i in enumerate(idx):
        mujoco.mj_contactForce(model, data, int(i), wrench)
        fn = float(wrench[0])
        # the frame's rows are the normal and tangents; the force acts on the first object
        f_world = frames[i].T @ wrench[:3]
        cloth_is_first = flex[i, 0] == flex_id
        forces[k] = -f_world if cloth_is_first else f_world
        normals[k] = fn
        g = int(geom[i, 1] if cloth_is_first else geom[i, 0])
        body = int(model.geom_bodyid[g])
        name = model.body(body).name if body > 0 else model.geom(g).name
        per_body[name] = per_body.get(name, 0.0) + fn
    return ClothContacts(
        count=len(idx),
        total_normal=float(normals.sum()),
        max_normal=float(normals.max()),
        per_body=per_body,
        points=np.asarray(con.pos[:n])[idx].copy(),
        forces=forces,
    )
