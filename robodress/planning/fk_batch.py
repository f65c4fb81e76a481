"""Forward kinematics of the rig's collision spheres over a batch of configurations.

The body tree of the rig's MJCF is compiled once into a short list of numpy
operations, so the sphere centres of N configurations cost one pass over the
tree (no MuJoCo call, no Python loop over configurations). A frame is kept as
its three world axes and its origin, each shape (N, 3); a hinge about a body
axis then mixes two of them. Joints that are not active are held at fixed
angles and folded into constant transforms, and bodies that no active joint
moves are computed once. The composition follows ``mj_kinematics`` (body
offset, then each joint's rotation about its anchor), as
:mod:`robodress.model.casadi_fk` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from robodress.errors import ModelError
from robodress.model.rig import RigModel

Transform = tuple[np.ndarray, np.ndarray]  # (R (3, 3), p (3,)): x -> R x + p
Frame = list[np.ndarray]  # [x, y, z, p]: world axes and origin, each (N, 3)
_AXIS_TOL = 1e-12


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def _cross_matrix(axis: np.ndarray) -> np.ndarray:
    return np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    k = _cross_matrix(axis)
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _compose(a: Transform, b: Transform) -> Transform:
    """The transform a followed by b (b expressed in a's frame)."""
    return a[0] @ b[0], a[1] + a[0] @ b[1]


@dataclass(frozen=True)
class _Rotation:
    """One active hinge: the frame turns about ``axis`` (its own frame) by q[col] - qpos0."""

    col: int
    axis: np.ndarray
    cols: tuple[int, int] | None  # the two axes mixed when the axis is +-e_k, else None
    sign: float


@dataclass(frozen=True)
class _BodyStep:
    """How a moving body's frame follows from its parent's frame (or a constant).

    For each active hinge: a constant transform (body offset, inactive joints, anchor),
    then the turn.
    """

    body: int
    parent: int  # moving parent body id, or -1 when the parent is fixed
    transforms: tuple[_Const, ...]  # one before each rotation (or one, with none)
    raw: tuple[Transform, ...]  # the same transforms as (R, p)
    rotations: tuple[_Rotation, ...]


@dataclass(frozen=True)
class _Const:
    """A constant transform compiled to its non-zero terms (applied to a frame's axes)."""

    shift: tuple[tuple[int, float], ...]  # origin += sum of axis[k] * v
    axes: tuple[tuple[tuple[int, float], ...], ...] | None  # new axis k = sum axis[i] * v

    @classmethod
    def of(cls, t: Transform) -> _Const:
        rc, pc = t
        shift = tuple((k, float(pc[k])) for k in range(3) if pc[k] != 0.0)
        if np.allclose(rc, np.eye(3), rtol=0.0, atol=1e-15):
            return cls(shift, None)
        axes = tuple(
            tuple((i, float(rc[i, k])) for i in range(3) if rc[i, k] != 0.0) for k in range(3)
        )
        return cls(shift, axes)


def _apply(f: Frame, t: _Const) -> Frame:
    """Frame ``f`` followed by the constant transform ``t``."""
    p = f[3]
    for k, v in t.shift:
        p = p + f[k] * v
    if t.axes is None:
        return [f[0], f[1], f[2], p]
    axes = []
    for terms in t.axes:
        acc = f[terms[0][0]] * terms[0][1]
        for i, v in terms[1:]:
            acc = acc + f[i] * v
        axes.append(acc)
    return [axes[0], axes[1], axes[2], p]


def _turn(f: Frame, rot: _Rotation, s: np.ndarray, c: np.ndarray) -> Frame:
    """Frame ``f`` turned about its own ``rot.axis``; s, c: sine and cosine, shape (N, 1).

    For an axis along -e_k, ``s`` is the sine of the negated angle.
    """
    out = list(f)
    if rot.cols is not None:
        i, j = rot.cols
        out[i] = c * f[i] + s * f[j]
        out[j] = c * f[j] - s * f[i]
        return out
    k = _cross_matrix(rot.axis)
    k2 = k @ k
    for col in range(3):
        rk = sum(f[i] * k[i, col] for i in range(3))
        rk2 = sum(f[i] * k2[i, col] for i in range(3))
        out[col] = f[col] + s * rk + (1 - c) * rk2
    return out


class BatchSphereFK:
    """World centres of a rig's collision spheres for a batch of active-joint vectors.

    Args:
        rig: The rig (hinge joints only).
        joints: Indices into q of the active joints, shape (d,).
        q_fixed: Full joint vector holding the inactive joints [rad], shape (nq,).

    Attributes:
        moving: Sphere indices (into ``rig.spheres``) that an active joint moves, shape (m,).
        fixed: The other sphere indices, shape (ns - m,).
        fixed_centers: World centres of the fixed spheres [m], shape (ns - m, 3).
        moved_by: For each sphere, which active joints move it, bool shape (ns, d).
        steps: Per moving body, its constant transforms and rotations (root first).
        local: Moving sphere centres in the frame after their body's last rotation [m], (m, 3).
    """

    def __init__(self, rig: RigModel, joints: np.ndarray, q_fixed: np.ndarray) -> None:
        m = rig.mj_model
        self.rig = rig
        self.joints = np.asarray(joints, dtype=int)
        q_fixed = np.asarray(q_fixed, dtype=float)
        col_of_adr = {int(rig.joints[i].qpos_adr): c for c, i in enumerate(self.joints)}
        fixed_frames: dict[int, Transform] = {0: (np.eye(3), np.zeros(3))}
        pending: dict[int, Transform] = {}  # moving body: transform after its last rotation
        self._steps: list[_BodyStep] = []
        self._offsets = np.zeros(len(self.joints))
        moved_by = np.zeros((m.nbody, len(self.joints)), dtype=bool)
        for b in range(1, m.nbody):
            parent = int(m.body_parentid[b])
            moving_parent = parent in pending
            start = pending[parent] if moving_parent else fixed_frames[parent]
            current = _compose(start, (_quat_to_mat(m.body_quat[b]), m.body_pos[b].copy()))
            moved_by[b] = moved_by[parent]
            transforms, rotations = [], []
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                    raise ModelError(rig.path, f"joint[{m.joint(j).name}]", "planning needs hinges")
                adr = int(m.jnt_qposadr[j])
                axis = m.jnt_axis[j] / np.linalg.norm(m.jnt_axis[j])
                anchor = m.jnt_pos[j].copy()
                current = _compose(current, (np.eye(3), anchor))
                if adr in col_of_adr:
                    col = col_of_adr[adr]
                    transforms.append(current)
                    rotations.append(_rotation(col, axis))
                    self._offsets[col] = float(m.qpos0[adr])
                    moved_by[b, col] = True
                    current = (np.eye(3), -anchor)
                else:
                    turn = (_rodrigues(axis, q_fixed[adr] - m.qpos0[adr]), np.zeros(3))
                    current = _compose(_compose(current, turn), (np.eye(3), -anchor))
            if not rotations and not moving_parent:
                fixed_frames[b] = current
                continue
            if not rotations:  # moved only through its parent
                transforms, current = [current], (np.eye(3), np.zeros(3))
            consts = tuple(_Const.of(t) for t in transforms)
            self._steps.append(
                _BodyStep(
                    b, parent if moving_parent else -1, consts, tuple(transforms), tuple(rotations)
                )
            )
            pending[b] = current
        sph = rig.spheres
        is_moving = np.array([int(b) in pending for b in sph.body_ids], dtype=bool)
        self.moving = np.flatnonzero(is_moving)
        self.fixed = np.flatnonzero(~is_moving)
        self.moved_by = moved_by[sph.body_ids]
        self.fixed_centers = np.array(
            [
                _compose(fixed_frames[int(sph.body_ids[i])], (np.eye(3), sph.local_centers[i]))[1]
                for i in self.fixed
            ]
        ).reshape(-1, 3)
        # Moving sphere centres in the frame after their body's last rotation.
        bodies = sph.body_ids[self.moving]
        self._local = np.array(
            [
                _compose(pending[int(b)], (np.eye(3), c))[1]
                for b, c in zip(bodies, sph.local_centers[self.moving])
            ]
        ).reshape(-1, 3)
        self._signs = np.ones(len(self.joints))
        for step in self._steps:
            for rot in step.rotations:
                self._signs[rot.col] = rot.sign
        self._groups = []
        for b in np.unique(bodies):
            idx = np.flatnonzero(bodies == b)
            terms = tuple(
                (k, self._local[idx, k][None, :, None])
                for k in range(3)
                if np.any(self._local[idx, k] != 0.0)
            )
            self._groups.append((int(b), idx, terms))
        self.steps = tuple(self._steps)
        self.local = self._local

    def frames(self, Q: np.ndarray) -> dict[int, Frame]:
        """Frames of the moving bodies after their last rotation, by body id.

        Args:
            Q: Active joint vectors [rad], shape (N, d).

        Returns:
            For each moving body, [x, y, z, p]: world axes and origin [m], each (N, 3).
        """
        angle = Q - self._offsets
        sin = np.sin(angle) * self._signs
        cos = np.cos(angle)
        out: dict[int, Frame] = {}
        for step in self._steps:
            if step.parent < 0:  # constants of shape (1, 3) broadcast against (N, 1)
                f = [v[None, :] for v in (*step.raw[0][0].T, step.raw[0][1])]
            else:
                f = _apply(out[step.parent], step.transforms[0])
            for i, rot in enumerate(step.rotations):
                if i > 0:
                    f = _apply(f, step.transforms[i])
                c = rot.col
                f = _turn(f, rot, sin[:, c : c + 1], cos[:, c : c + 1])
            out[step.body] = f
        return out

    def moving_centers(self, Q: np.ndarray) -> np.ndarray:
        """World centres of the moving spheres [m], shape (N, m, 3), for Q of shape (N, d)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        frames = self.frames(Q)
        out = np.empty((Q.shape[0], len(self.moving), 3))
        for body, idx, terms in self._groups:
            f = frames[body]
            acc = f[3][:, None, :]
            for k, w in terms:
                acc = acc + f[k][:, None, :] * w
            out[:, idx] = acc
        return out

    def centers(self, Q: np.ndarray) -> np.ndarray:
        """World centres of all spheres in ``rig.spheres`` order [m], shape (N, ns, 3)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        out = np.empty((Q.shape[0], len(self.rig.spheres.radii), 3))
        out[:, self.moving] = self.moving_centers(Q)
        out[:, self.fixed] = self.fixed_centers
        return out


def _rotation(col: int, axis: np.ndarray) -> _Rotation:
    big = int(np.argmax(np.abs(axis)))
    if np.all(np.abs(np.delete(axis, big)) < _AXIS_TOL):
        return _Rotation(col, axis, ((big + 1) % 3, (big + 2) % 3), float(np.sign(axis[big])))
    return _Rotation(col, axis, None, 1.0)
