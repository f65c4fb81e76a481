"""Start poses for far targets: a library of collision-free poses indexed by effector position.

A keyframe target can lie across a joint limit from ``q_n``, where a local solver
stalls (about one far target in five on the reference arm). The library holds
random collision-free poses of the joints that move the effectors, with the
effector positions they reach; a solve that does not reach its target from
``q_n`` restarts from the library poses whose effectors are nearest to the
targets. Other active joints (e.g. an anchored arm) keep their start values.
"""

from __future__ import annotations

import numpy as np

from robodress.ik.check import PoseChecker


class SeedLibrary:
    """Collision-free poses of the effector joints and where they put the effectors.

    Args:
        checker: The solver's checker (its FK, sites and sphere pairs).
        active: Joint indices (into q) that the library varies, shape (nv,).
        q_held: Values of the other joints while sampling [rad], shape (nq,).
        size: Number of poses to keep.
        rng: Random source.
        clearance: Smallest sphere surface distance of a kept pose [m].
    """

    def __init__(
        self,
        checker: PoseChecker,
        active: np.ndarray,
        q_held: np.ndarray,
        size: int,
        rng: np.random.Generator,
        clearance: float = 0.01,
    ) -> None:
        rig = checker.rig
        poses: list[np.ndarray] = []
        positions: list[np.ndarray] = []
        for _ in range(50 * size):
            if len(poses) >= size:
                break
            q = q_held.copy()
            q[active] = rng.uniform(rig.q_min[active], rig.q_max[active])
            gaps = checker.clearances(q, None)
            if len(gaps) and gaps.min() < clearance:
                continue
            poses.append(q[active])
            positions.append(checker.data.site_xpos[checker.site_ids].copy())
        self.poses = np.array(poses).reshape(-1, len(active))
        self.positions = np.array(positions).reshape(len(self.poses), -1, 3)

    def nearest(self, targets: np.ndarray, k: int) -> np.ndarray:
        """The ``k`` poses whose effectors are nearest to ``targets`` (ne, 3), shape (k, nv)."""
        if k <= 0 or len(self.poses) == 0:
            return self.poses[:0]
        dist = np.linalg.norm(self.positions - targets[None], axis=2).sum(axis=1)
        order = np.argsort(dist)[:k]
        return self.poses[order]
