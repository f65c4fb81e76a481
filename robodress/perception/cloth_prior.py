"""A physics prior for the cloth estimate: a coarse flex driven by the robot's state.

Depth shows a garment's surface but not its slide along itself: when a clamp drags a
sleeve up an arm, or the dressed arm carries it, consecutive frames look alike while
the cloth moves along the tube. A coarse copy of the garment in MuJoCo (the twin's
own flex model, a few hundred vertices, a 4 ms step) moved by the measured joint
state predicts that slide: the robot's capsules push and drag it by contact and
friction, and the gripped vertices follow the grippers' poses.

Each frame, the estimator starts its fit from the last estimate moved by the prior's
motion since the last frame (:meth:`ClothPrior.motion`); the fit then corrects the
prior (:meth:`ClothPrior.correct`): its vertices are pulled to the fitted mesh, so
the coarse model never drifts far from what the camera sees.

The prior runs on its own model of the rig (kinematic: the joints are set from the
measured state every step) and of the garment (nominal mass, friction and stiffness:
it does not know the real cloth's), so in the twin it is not the ground truth.
Gripped vertices are pinned kinematically (no compile-time equalities), so grips
and releases can come at any time.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass

import mujoco
import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.spatial import cKDTree

from robodress.errors import ConfigError, UnknownNameError


def surface_weights(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, candidates: int = 8
) -> sp.csr_matrix:
    """Barycentric weights of the mesh point nearest each of ``points``.

    Carries positions and motions between two meshes of one garment: with both rest
    shapes in one frame, row i interpolates ``points[i]``'s closest point on the mesh
    ``(vertices, faces)`` from that triangle's three vertices.

    Args:
        vertices: The mesh's vertices, shape (n, 3).
        faces: Its triangles, shape (f, 3).
        points: Points to carry, shape (p, 3).
        candidates: Triangles tried per point (those with the nearest centroids).

    Returns:
        W: Shape (len(points), len(vertices)), three weights per row summing to 1.
    """
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces, dtype=np.int64)
    pts = np.asarray(points, dtype=float)
    k = min(candidates, len(F))
    _, cand = cKDTree(V[F].mean(axis=1)).query(pts, k=k)  # nearest triangles by centroid
    cand = cand.reshape(len(pts), k)
    tris = V[F[cand.reshape(-1)]]
    near = trimesh.triangles.closest_point(tris, np.repeat(pts, k, axis=0))
    dist = np.linalg.norm(near - np.repeat(pts, k, axis=0), axis=1).reshape(len(pts), k)
    best = np.argmin(dist, axis=1)
    tri = cand[np.arange(len(pts)), best]
    closest = near.reshape(len(pts), k, 3)[np.arange(len(pts)), best]
    corners = F[tri]
    bary = trimesh.triangles.points_to_barycentric(V[corners], closest)
    bary = np.clip(bary, 0.0, None)
    bary /= bary.sum(axis=1, keepdims=True)
    rows = np.repeat(np.arange(len(pts)), 3)
    return sp.csr_matrix((bary.reshape(-1), (rows, corners.reshape(-1))), shape=(len(pts), len(V)))


PIN_MASS = 1e3  # [kg] a pinned vertex's mass: the cloth cannot move it within a step
MAX_SPAN = 0.25  # [s] the longest span one call of ClothPrior.advance steps
#: [m] The farthest a template vertex may lie from the prior's rest surface: further, the
#: prior's garment is not the template's (another garment, another size).
MAX_REST_GAP = 0.01


@dataclass
class _Pin:
    vertex_ids: np.ndarray  # coarse vertex ids, (k,)
    local: np.ndarray  # offsets in the gripper's frame, (k, 3)
    points: np.ndarray  # the pinned vertices' world positions at the prior's time, (k, 3)


class ClothPrior:
    """The coarse garment, stepped with the robot's measured state.

    Args:
        scene: A twin scene of the garment at the prior's resolution (any grip
            equalities it declares are switched off; gripping is kinematic here).
        template_rest: The estimator's template rest shape [m], shape (n, 3), in the
            same garment frame as ``scene.garment`` (the same generator, other size).
        template_faces: The template's triangles, shape (f, 3).
        template_vertices: The template's world positions now [m], shape (n, 3).
        q: Joint positions now [rad], shape (nq,).
        stamp: Time of ``q`` and ``template_vertices`` [s].
    """

    def __init__(
        self,
        scene,  # noqa: ANN001 - robodress.hal.sim.SimScene
        template_rest: np.ndarray,
        template_faces: np.ndarray,
        template_vertices: np.ndarray,
        q: np.ndarray,
        stamp: float,
    ) -> None:
        self.scene = scene
        # Its own copy: pinning changes masses and constants of the model.
        self.model = copy.deepcopy(scene.model)
        self.data = mujoco.MjData(self.model)
        integration = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(self.model, self.data, scene.settled, integration)
        for ids in scene.grip_eq_ids.values():
            self.data.eq_active[np.asarray(ids, dtype=np.int64)] = 0
        coarse_rest = scene.garment.vertices
        template_rest = np.asarray(template_rest, dtype=float)
        self.to_template = surface_weights(coarse_rest, scene.garment.faces, template_rest)
        self.from_template = surface_weights(template_rest, template_faces, coarse_rest)
        gap = float(
            np.max(np.linalg.norm(self.to_template @ coarse_rest - template_rest, axis=1))
        )
        if gap > MAX_REST_GAP:
            raise ConfigError(
                None,
                "camera.prior_vertices",
                f"the prior's garment ({scene.garment.n_vertices} vertices) does not match "
                f"the template (up to {gap * 100:.1f} cm apart at rest): the prior rebuilds "
                "the scene's garment from its parameters, so a custom garment has none",
            )
        self._coarse_rest = coarse_rest
        self._template_rest = template_rest
        self._base = self.model.body_pos[scene.vertex_body_ids].copy()
        self._mass = self.model.body_mass[scene.vertex_body_ids].copy()
        self._qadr = scene.vertex_qadr
        self._dofs = scene.vertex_dofs
        self.nq = scene.rig.nq
        self.n_template = len(self._template_rest)
        self.dt = float(self.model.opt.timestep)
        self._q = _joint_vector(q, self.nq)
        self.stamp = float(stamp)
        self._pins: dict[str, _Pin] = {}
        self._set_robot(self._q, np.zeros(self.nq))
        start = _template_positions(template_vertices, self.n_template)
        self._set_vertices(self.from_template @ start)
        self.data.qvel[self._dofs.reshape(-1)] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._mark = self.vertices()

    # --- state ---------------------------------------------------------------------------
    def vertices(self) -> np.ndarray:
        """The coarse garment's world positions now [m], shape (m, 3)."""
        return self._base + self.data.qpos[self._qadr]

    def _set_vertices(self, x: np.ndarray) -> None:
        self.data.qpos[self._qadr] = x - self._base

    def _set_robot(self, q: np.ndarray, dq: np.ndarray) -> None:
        self.data.qpos[: self.nq] = q
        self.data.qvel[: self.nq] = dq
        self.data.ctrl[: self.nq] = q

    # --- grips ---------------------------------------------------------------------------
    def grip(self, effector: str, template_ids: np.ndarray, T_world_body: np.ndarray) -> None:
        """Pin the coarse vertices nearest the gripped template vertices to a gripper."""
        ids = np.asarray(template_ids, dtype=np.int64).reshape(-1)
        if ids.size == 0:
            return
        if ids.min() < 0 or ids.max() >= len(self._template_rest):
            raise ConfigError(None, "vertex_ids", "vertex index outside the template")
        _, near = cKDTree(self._coarse_rest).query(self._template_rest[ids])
        coarse = np.unique(near)
        T = np.asarray(T_world_body, dtype=float)
        points = self.vertices()[coarse]
        local = (points - T[:3, 3]) @ T[:3, :3]
        self._pins[effector] = _Pin(coarse, local, points)
        self._set_pinned_mass()

    @property
    def gripping(self) -> list[str]:
        """Effectors holding the coarse garment."""
        return list(self._pins)

    def release(self, effector: str) -> None:
        """Let go of ``effector``'s vertices (no-op when it holds nothing)."""
        self._pins.pop(effector, None)
        self._set_pinned_mass()

    def _set_pinned_mass(self) -> None:
        """Make pinned vertices heavy and weightless, the others as built.

        A pinned vertex's position is set every step; as a light body the cloth's edge
        constraints would move it within the step. Heavy, it takes no share of the
        constraints' corrections: a kinematic pin. The constraints' softness is scaled
        by inverse weights MuJoCo computes once from the masses, so they are computed
        again (on scratch data: ``mj_setConst`` overwrites the state it is given);
        without that the pinned vertices flew off.
        """
        pinned = np.zeros(len(self._base), dtype=bool)
        for pin in self._pins.values():
            pinned[pin.vertex_ids] = True
        bodies = self.scene.vertex_body_ids
        self.model.body_mass[bodies] = np.where(pinned, PIN_MASS, self._mass)
        self.model.body_gravcomp[bodies] = pinned.astype(float)
        mujoco.mj_setConst(self.model, mujoco.MjData(self.model))

    # --- stepping ------------------------------------------------------------------------
    def advance(self, stamp: float, q: np.ndarray, poses: Mapping[str, np.ndarray]) -> None:
        """Step the coarse garment to ``stamp``, the robot moving linearly to ``q``.

        Whole steps only: the prior stops at the last step before ``stamp`` and the
        next call goes on from there. After a gap longer than ``MAX_SPAN`` (frames or
        ticks missed) it steps the last ``MAX_SPAN`` only, so that a pause does not
        hold up the next frame.

        Args:
            stamp: Time to reach [s] (no-op unless it is at least one step ahead).
            q: Joint positions at ``stamp`` [rad], shape (nq,).
            poses: Pose (4, 4) at ``stamp`` of every gripping effector, in the frame
                its grip was taken in.

        Raises:
            UnknownNameError: A gripping effector has no pose.
            ValueError: ``q`` is not a finite (nq,) vector.
        """
        q = _joint_vector(q, self.nq)
        if float(stamp) - self.stamp > MAX_SPAN:  # a long gap: catch up on its end only
            self.stamp = float(stamp) - MAX_SPAN
        span = float(stamp) - self.stamp
        steps = int(np.floor(span / self.dt + 1e-6))
        for eff in self._pins:
            if eff not in poses:
                raise UnknownNameError("body pose", eff, list(poses))
        if steps < 1:
            return
        q0, dq = self._q, (q - self._q) / span
        ends = {}
        for eff, pin in self._pins.items():
            T1 = np.asarray(poses[eff], dtype=float)
            ends[eff] = pin.local @ T1[:3, :3].T + T1[:3, 3]
        for k in range(steps):  # the state at the step's start, moving on at dq and v
            s = k * self.dt / span
            self._set_robot(q0 + s * (q - q0), dq)
            for eff, pin in self._pins.items():
                p0, p1 = pin.points, ends[eff]
                self.data.qpos[self._qadr[pin.vertex_ids]] = (
                    p0 + s * (p1 - p0) - self._base[pin.vertex_ids]
                )
                self.data.qvel[self._dofs[pin.vertex_ids]] = (p1 - p0) / span
            mujoco.mj_step(self.model, self.data)
        reached = steps * self.dt / span  # the rest of the span waits for the next call
        self.stamp += steps * self.dt
        self._q = q0 + reached * (q - q0)
        for eff, pin in self._pins.items():
            pin.points = pin.points + reached * (ends[eff] - pin.points)

    # --- coupling with the estimate ------------------------------------------------------
    def motion(self) -> np.ndarray:
        """The template's motion the prior predicts since the last correction [m], (n, 3)."""
        return self.to_template @ (self.vertices() - self._mark)

    def correct(self, template_vertices: np.ndarray, gain: float = 1.0) -> None:
        """Pull the coarse garment to a fitted template mesh (its free vertices).

        Args:
            template_vertices: The fitted mesh [m], shape (n, 3), template order.
            gain: Share of the gap closed, in [0, 1] (velocities shrink by as much).
        """
        if not 0.0 <= gain <= 1.0:
            raise ValueError(f"prior gain must be in [0, 1], got {gain}")
        x = self.vertices()
        target = self.from_template @ _template_positions(template_vertices, self.n_template)
        free = np.ones(len(x), dtype=bool)
        for pin in self._pins.values():
            free[pin.vertex_ids] = False
        g = np.where(free, float(gain), 0.0)
        x += g[:, None] * (target - x)
        self._set_vertices(x)
        self.data.qvel[self._dofs] *= (1.0 - g)[:, None]
        mujoco.mj_forward(self.model, self.data)
        self._mark = self.vertices()


def _joint_vector(q: np.ndarray, nq: int) -> np.ndarray:
    """``q`` as a finite (nq,) float vector, or a ValueError saying what it is."""
    out = np.array(q, dtype=float).reshape(-1)
    if out.shape != (nq,) or not np.all(np.isfinite(out)):
        raise ValueError(f"joint positions must be {nq} finite values, got shape {out.shape}")
    return out


def _template_positions(vertices: np.ndarray, n: int) -> np.ndarray:
    """``vertices`` as finite (n, 3) positions, or a ValueError saying what they are."""
    out = np.asarray(vertices, dtype=float)
    if out.shape != (n, 3) or not np.all(np.isfinite(out)):
        raise ValueError(f"template positions must be finite ({n}, 3), got shape {out.shape}")
    return out
