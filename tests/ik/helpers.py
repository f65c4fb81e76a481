"""Helpers of the IK tests: boxes, clearances and random collision-free poses."""

from __future__ import annotations

import numpy as np

from robodress.model import MujocoKinematics, RigModel
from robodress.safety import CommandBox, JointLimits, command_box

RIGHT_ARM = list(range(7, 13))


def tick_box(rig: RigModel, q_n: np.ndarray) -> CommandBox:
    """The safety module's limits and speed window around the last command."""
    limits = JointLimits.from_rig(rig)
    return command_box(limits, q_n, np.zeros(rig.nq), rig.control_dt, use_acceleration=False)


def active_clearance(rig: RigModel, kin: MujocoKinematics, q: np.ndarray) -> float:
    """Smallest surface distance over the rig pairs involving a right-arm sphere [m]."""
    names = [rig.mj_model.body(int(b)).name for b in rig.spheres.body_ids]
    mask = np.array([n.startswith("r_") for n in names])
    pairs = rig.spheres.pairs_involving(mask)
    c = kin.sphere_centers(q)
    r = rig.spheres.radii
    d = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1) - r[pairs[:, 0]] - r[pairs[:, 1]]
    return float(d.min())


def free_pose(rig: RigModel, kin: MujocoKinematics, rng: np.random.Generator) -> np.ndarray:
    """A random pose whose right arm is 5 mm clear of everything."""
    while True:
        q = rig.random_configuration(rng)
        if active_clearance(rig, kin, q) > 0.005:
            return q
