"""A fast sphere collision checker for batches of configurations.

Validity of a configuration: every checked pair of spheres is separated, where
the spheres are the rig's (torso, arms: ``rig.spheres`` and its pairs) plus
static obstacle spheres passed in (e.g. a mannequin arm). Only the pairs that
the active joints can change are evaluated per configuration; the others are
constant and checked once (:attr:`SphereChecker.fixed_clearance`).

Besides validity the checker gives, for each pair, an upper bound on how fast
its clearance can shrink per radian of each active joint (:attr:`weights`,
from :mod:`robodress.planning.levers`), which lets :mod:`.motion` certify
whole edges rather than samples on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robodress.errors import PlanningError
from robodress.model.rig import RigModel
from robodress.planning.fk_batch import BatchSphereFK
from robodress.planning.levers import sphere_levers


@dataclass(frozen=True)
class ObstacleSpheres:
    """Static obstacle spheres in the world frame.

    Attributes:
        centers: Centres [m], shape (k, 3).
        radii: Radii [m], shape (k,).
    """

    centers: np.ndarray
    radii: np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.centers, dtype=float).reshape(-1, 3)
        r = np.asarray(self.radii, dtype=float).reshape(-1)
        if len(c) != len(r) or not (np.all(np.isfinite(c)) and np.all(r >= 0)):
            raise PlanningError("invalid_input", "obstacles need (k, 3) centres and k radii >= 0")
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "radii", r)

    @classmethod
    def empty(cls) -> ObstacleSpheres:
        return cls(np.zeros((0, 3)), np.zeros(0))


class SphereChecker:
    """Sphere clearance of configurations of a subset of the rig's joints.

    Args:
        rig: The rig.
        joints: Indices into q of the active joints, shape (d,).
        q_fixed: Full joint vector holding the other joints [rad], shape (nq,).
        obstacles: Static obstacle spheres, checked against every sphere the active joints move.
        margin: Required clearance between sphere surfaces [m] (0: touching is allowed).

    Attributes:
        dim: Number of active joints d.
        lower, upper: Active joint limits [rad], shape (d,).
        pairs: Checked sphere pairs as indices into the combined list (rig spheres, then
            obstacles), shape (P, 2).
        weights: Per pair and active joint, a bound on the clearance's rate of change
            [m/rad], shape (P, d): |c_p(q + dq) - c_p(q)| <= weights @ |dq|.
        fixed_clearance: Smallest clearance of the pairs no active joint moves [m] (inf if none).
    """

    def __init__(
        self,
        rig: RigModel,
        joints: np.ndarray,
        q_fixed: np.ndarray,
        obstacles: ObstacleSpheres | None = None,
        margin: float = 0.0,
    ) -> None:
        self.rig = rig
        self.joints = np.asarray(joints, dtype=int)
        self.q_fixed = np.asarray(q_fixed, dtype=float).copy()
        if self.q_fixed.shape != (rig.nq,):
            raise PlanningError("invalid_input", f"q_fixed must have shape ({rig.nq},)")
        self.dim = len(self.joints)
        self.lower = rig.q_min[self.joints].copy()
        self.upper = rig.q_max[self.joints].copy()
        self.margin = float(margin)
        obstacles = ObstacleSpheres.empty() if obstacles is None else obstacles
        self.obstacles = obstacles
        self.fk = BatchSphereFK(rig, self.joints, self.q_fixed)
        sph = rig.spheres
        ns = len(sph.radii)
        n_obs = len(obstacles.radii)
        self.radii = np.concatenate([sph.radii, obstacles.radii])
        moved = np.zeros((ns + n_obs, self.dim), dtype=bool)
        moved[:ns] = self.fk.moved_by
        is_moving = np.asarray(moved.any(axis=1), dtype=bool)
        rig_pairs = np.asarray(sph.pairs, dtype=int).reshape(-1, 2)
        obs_pairs = np.array(
            [(i, ns + k) for i in self.fk.moving for k in range(n_obs)], dtype=int
        ).reshape(-1, 2)
        all_pairs = np.concatenate([rig_pairs, obs_pairs])
        live = is_moving[all_pairs[:, 0]] | is_moving[all_pairs[:, 1]]
        self.pairs = all_pairs[live]
        self._reach = self.radii[self.pairs[:, 0]] + self.radii[self.pairs[:, 1]] + self.margin
        # Sphere slots: moving spheres first, then the constant ones (fixed rig spheres, obstacles).
        const_ids = np.concatenate([self.fk.fixed, ns + np.arange(n_obs)]).astype(int)
        self._const_centers = np.concatenate([self.fk.fixed_centers, obstacles.centers])
        slot = np.empty(ns + n_obs, dtype=int)
        slot[self.fk.moving] = np.arange(len(self.fk.moving))
        slot[const_ids] = len(self.fk.moving) + np.arange(len(const_ids))
        ia, ib = slot[self.pairs[:, 0]], slot[self.pairs[:, 1]]
        # Each live pair has a moving sphere; put it first so one (m x S) Gram matrix suffices.
        self._ia, self._ib = np.minimum(ia, ib), np.maximum(ia, ib)
        self._n_slots = len(self.fk.moving) + len(const_ids)
        self._flat = self._ia * self._n_slots + self._ib
        self._const_sq = np.einsum("sk,sk->s", self._const_centers, self._const_centers)
        dead = all_pairs[~live]
        if len(dead):
            centers = np.zeros((ns + n_obs, 3))
            centers[const_ids] = self._const_centers
            gap = np.linalg.norm(centers[dead[:, 0]] - centers[dead[:, 1]], axis=1)
            reach = self.radii[dead[:, 0]] + self.radii[dead[:, 1]] + self.margin
            self.fixed_clearance = float((gap - reach).min())
        else:
            self.fixed_clearance = float("inf")
        levers = np.zeros((ns + n_obs, self.dim))
        levers[:ns] = sphere_levers(self.fk)
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        self.weights = levers[a] * (moved[a] & ~moved[b]) + levers[b] * (moved[b] & ~moved[a])

    def full(self, Q: np.ndarray) -> np.ndarray:
        """Full joint vectors for active-joint vectors: shape (N, nq) for Q of shape (N, d)."""
        Q = np.atleast_2d(Q)
        out = np.repeat(self.q_fixed[None, :], len(Q), axis=0)
        out[:, self.joints] = Q
        return out

    def clearances(self, Q: np.ndarray) -> np.ndarray:
        """Surface distance minus margin of every checked pair [m], shape (N, P); < 0: collision.

        Args:
            Q: Active joint vectors [rad], shape (N, d).
        """
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        n = len(Q)
        moving = self.fk.moving_centers(Q)
        centers = np.concatenate(
            [moving, np.broadcast_to(self._const_centers, (n, *self._const_centers.shape))], axis=1
        )
        # |a - b|^2 = |a|^2 + |b|^2 - 2 a.b: one batched Gram product instead of two gathers.
        gram = (moving @ centers.transpose(0, 2, 1)).reshape(n, -1)
        sq = np.concatenate(
            [
                np.einsum("nsk,nsk->ns", moving, moving),
                np.broadcast_to(self._const_sq, (n, len(self._const_sq))),
            ],
            axis=1,
        )
        d2 = sq[:, self._ia] + sq[:, self._ib] - 2.0 * gram[:, self._flat]
        return np.sqrt(np.maximum(d2, 0.0)) - self._reach

    def min_clearance(self, Q: np.ndarray) -> np.ndarray:
        """Smallest clearance per configuration [m], shape (N,), including the constant pairs."""
        c = self.clearances(Q)
        low = c.min(axis=1) if c.shape[1] else np.full(len(c), np.inf)
        return np.minimum(low, self.fixed_clearance)

    def in_limits(self, Q: np.ndarray) -> np.ndarray:
        """Whether each configuration lies within the joint limits, shape (N,)."""
        Q = np.atleast_2d(Q)
        return np.all((Q >= self.lower) & (Q <= self.upper), axis=1)

    def is_valid(self, Q: np.ndarray) -> np.ndarray:
        """Collision-free and within limits, per configuration, shape (N,) bool."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        return (self.min_clearance(Q) >= 0.0) & self.in_limits(Q)

    def valid(self, q: np.ndarray) -> bool:
        """Validity of one active-joint vector, shape (d,)."""
        return bool(self.is_valid(q[None, :])[0])
