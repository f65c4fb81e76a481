"""Numeric forward kinematics and Jacobians from MuJoCo.

One :class:`MujocoKinematics` owns a private ``MjData`` so callers never disturb
a simulation's state. Frames: positions and rotations are ``*_world`` (the
rig's base is the world).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from robodress.model.rig import RigModel


@dataclass(frozen=True)
class FKResult:
    """Pose of one site.

    Attributes:
        p_world: Position [m], shape (3,).
        R_world_site: Rotation matrix, shape (3, 3).
    """

    p_world: np.ndarray
    R_world_site: np.ndarray


class MujocoKinematics:
    """FK, Jacobians and sphere centres of a rig, computed by MuJoCo."""

    def __init__(self, rig: RigModel) -> None:
        self.rig = rig
        self.model = rig.mj_model
        self.data = mujoco.MjData(self.model)
        self._q = None

    def set_q(self, q: np.ndarray) -> None:
        """Set the joint vector (shape (nq,)) [rad] and run kinematics."""
        q = np.asarray(q, dtype=float)
        if self._q is not None and np.array_equal(q, self._q):
            return
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        self._q = q.copy()

    def _site_id(self, name: str) -> int:
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)
        if sid < 0:
            from robodress.errors import UnknownNameError

            names = [self.model.site(i).name for i in range(self.model.nsite)]
            raise UnknownNameError("site", name, names)
        return sid

    def site_pose(self, q: np.ndarray, site: str) -> FKResult:
        """World pose of a site at configuration q."""
        self.set_q(q)
        sid = self._site_id(site)
        return FKResult(
            self.data.site_xpos[sid].copy(), self.data.site_xmat[sid].reshape(3, 3).copy()
        )

    def site_jacobian(self, q: np.ndarray, site: str) -> tuple[np.ndarray, np.ndarray]:
        """Translational and rotational Jacobians of a site, each shape (3, nq)."""
        self.set_q(q)
        jacp = np.zeros((3, self.model.nv))
        jacr = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jacp, jacr, self._site_id(site))
        return jacp, jacr

    def body_pose(self, q: np.ndarray, body: str) -> FKResult:
        """World pose of a body frame at configuration q."""
        self.set_q(q)
        bid = self.rig.body_id(body)
        return FKResult(self.data.xpos[bid].copy(), self.data.xmat[bid].reshape(3, 3).copy())

    def joint_anchor(self, q: np.ndarray, joint: str) -> np.ndarray:
        """World position of a joint's anchor [m], shape (3,)."""
        self.set_q(q)
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        return self.data.xanchor[jid].copy()

    def sphere_centers(self, q: np.ndarray) -> np.ndarray:
        """World centres of the rig's collision spheres [m], shape (ns, 3)."""
        self.set_q(q)
        return self.data.geom_xpos[self.rig.spheres.geom_ids].copy()

    def capsules_world(self, q: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
        """Limb capsules in the world frame: (body, p0, p1, radius) each."""
        self.set_q(q)
        out = []
        for body, caps in self.rig.capsules.items():
            bid = self.rig.body_id(body)
            R = self.data.xmat[bid].reshape(3, 3)
            t = self.data.xpos[bid]
            for c in caps:
                out.append((body, R @ c.p0 + t, R @ c.p1 + t, c.radius))
        return out

    def min_sphere_clearance(
        self,
        q: np.ndarray,
        obstacle_centers: np.ndarray | None = None,
        obstacle_radii: np.ndarray | None = None,
    ) -> float:
        """Smallest sphere surface distance at ``q`` [m] (< 0: overlap).

        Over the rig's checked sphere pairs and, when given, between every rig sphere and
        the obstacle spheres (centres shape (m, 3), radii shape (m,), world frame).
        """
        c = self.sphere_centers(q)
        pairs = self.rig.spheres.pairs
        r = self.rig.spheres.radii
        gap = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
        d = gap - r[pairs[:, 0]] - r[pairs[:, 1]]
        best = float(d.min()) if len(d) else float("inf")
        if obstacle_radii is not None and len(obstacle_radii):
            to_obstacles = (
                np.linalg.norm(c[:, None] - obstacle_centers[None], axis=2)
                - r[:, None]
                - obstacle_radii[None]
            )
            best = min(best, float(to_obstacles.min()))
        return best
