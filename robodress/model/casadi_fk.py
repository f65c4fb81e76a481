"""The rig's forward kinematics as CasADi expressions, generated from the model.

Nothing here is written per rig: the body tree, joint axes and anchors, site
and sphere offsets are read from the compiled MuJoCo model and composed exactly
as ``mj_kinematics`` does (body offset, then each joint's rotation about its
anchor in order), so the CasADi FK agrees with MuJoCo to rounding error.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import mujoco
import numpy as np

from robodress.model.rig import RigModel

Sym = ca.SX | ca.MX


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def _axis_angle(axis: np.ndarray, angle: Sym) -> Sym:
    """Rodrigues rotation matrix about a unit ``axis`` by a symbolic ``angle``."""
    k = ca.DM([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return ca.DM.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * (k @ k)


@dataclass
class KinematicExpressions:
    """FK expressions of one symbolic joint vector.

    Attributes:
        body_R: World rotation of each body (by MuJoCo body id), 3x3 expressions.
        body_p: World position of each body, 3x1 expressions.
    """

    model: mujoco.MjModel
    body_R: dict[int, Sym]
    body_p: dict[int, Sym]

    def point(self, body_id: int, local: np.ndarray) -> Sym:
        """World position of a point fixed in a body, 3x1."""
        return self.body_p[body_id] + self.body_R[body_id] @ ca.DM(local)

    def site_position(self, site_id: int) -> Sym:
        return self.point(int(self.model.site_bodyid[site_id]), self.model.site_pos[site_id])

    def site_rotation(self, site_id: int) -> Sym:
        body = int(self.model.site_bodyid[site_id])
        return self.body_R[body] @ ca.DM(_quat_to_mat(self.model.site_quat[site_id]))

    def geom_position(self, geom_id: int) -> Sym:
        return self.point(int(self.model.geom_bodyid[geom_id]), self.model.geom_pos[geom_id])


def forward_expressions(rig: RigModel, q: Sym) -> KinematicExpressions:
    """Compose the body tree of ``rig`` for the symbolic joint vector ``q`` (nq x 1)."""
    m = rig.mj_model
    body_R: dict[int, Sym] = {0: ca.DM.eye(3)}
    body_p: dict[int, Sym] = {0: ca.DM.zeros(3, 1)}
    for b in range(1, m.nbody):
        parent = int(m.body_parentid[b])
        R = body_R[parent] @ ca.DM(_quat_to_mat(m.body_quat[b]))
        p = body_p[parent] + body_R[parent] @ ca.DM(m.body_pos[b])
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            angle = q[int(m.jnt_qposadr[j])] - float(m.qpos0[m.jnt_qposadr[j]])
            axis = m.jnt_axis[j]
            anchor = ca.DM(m.jnt_pos[j])
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                x_anchor = p + R @ anchor
                R = R @ _axis_angle(axis, angle)
                p = x_anchor - R @ anchor
            else:  # slide
                p = p + R @ ca.DM(axis) * angle
        body_R[b] = R
        body_p[b] = p
    return KinematicExpressions(m, body_R, body_p)


class CasadiKinematics:
    """Compiled CasADi Functions of the rig's FK.

    Attributes:
        q: The SX symbol the Functions are built on, shape (nq, 1).
        sphere_centers: Function q -> (ns, 3) world sphere centres [m].
    """

    def __init__(self, rig: RigModel) -> None:
        self.rig = rig
        self.q = ca.SX.sym("q", rig.nq)
        self.expr = forward_expressions(rig, self.q)
        centers = ca.horzcat(*[self.expr.geom_position(int(g)) for g in rig.spheres.geom_ids]).T
        self.sphere_centers = ca.Function("sphere_centers", [self.q], [centers])
        self._site_fns: dict[str, ca.Function] = {}

    def site_function(self, site: str) -> ca.Function:
        """Function q -> (p_world (3,1), R_world_site (3,3)) for a named site."""
        if site not in self._site_fns:
            sid = mujoco.mj_name2id(self.rig.mj_model, mujoco.mjtObj.mjOBJ_SITE, site)
            if sid < 0:
                from robodress.errors import UnknownNameError

                m = self.rig.mj_model
                raise UnknownNameError("site", site, [m.site(i).name for i in range(m.nsite)])
            p = self.expr.site_position(sid)
            R = self.expr.site_rotation(sid)
            self._site_fns[site] = ca.Function(f"fk_{site}", [self.q], [p, R])
        return self._site_fns[site]

    def site_jacobian_function(self, site: str) -> ca.Function:
        """Function q -> translational Jacobian (3, nq) of a named site."""
        p, _ = self.site_function(site)(self.q)
        return ca.Function(f"jac_{site}", [self.q], [ca.jacobian(p, self.q)])


def build_casadi_kinematics(rig: RigModel) -> CasadiKinematics:
    """Generate the CasADi FK of ``rig`` (no per-rig code)."""
    return CasadiKinematics(rig)
