"""The kinematic shadow: a commanded pose against the rig's spheres and the body's."""

from __future__ import annotations

import mujoco
import numpy as np

from robodress.errors import SafetyError
from robodress.model import MujocoKinematics, RigModel
from robodress.planning import ObstacleSpheres

#: Sphere overlap the shadow tolerates [m] (planned paths may touch: spheres are padded).
SHADOW_TOLERANCE = 0.002


class ShadowCheck:
    """Clearance of commanded poses against the rig's spheres and static obstacles.

    Args:
        rig: The rig.
        kin: Its numeric kinematics.
        obstacles: Static obstacle spheres (the body being dressed) [m].
        tolerance: Sphere overlap allowed [m].
    """

    def __init__(
        self,
        rig: RigModel,
        kin: MujocoKinematics,
        obstacles: ObstacleSpheres,
        tolerance: float = SHADOW_TOLERANCE,
    ) -> None:
        self.rig, self.kin, self.obstacles, self.tolerance = rig, kin, obstacles, tolerance
        self.refusals = 0
        self.checks = 0

    def clearance(self, q: np.ndarray) -> tuple[float, str]:
        """Smallest sphere gap at ``q`` [m] (< 0: overlap) and the two parts that have it."""
        c = self.kin.sphere_centers(q)
        s = self.rig.spheres
        pairs = s.pairs
        gaps = (
            np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
            - s.radii[pairs[:, 0]]
            - s.radii[pairs[:, 1]]
        )
        k = int(np.argmin(gaps)) if len(gaps) else -1
        best = float(gaps[k]) if k >= 0 else np.inf
        what = ""
        if k >= 0:
            what = f"{self._body(int(pairs[k, 0]))} and {self._body(int(pairs[k, 1]))}"
        if len(self.obstacles.radii):
            d = (
                np.linalg.norm(c[:, None] - self.obstacles.centers[None], axis=2)
                - s.radii[:, None]
                - self.obstacles.radii[None]
            )
            i, _ = np.unravel_index(int(np.argmin(d)), d.shape)
            if d.min() < best:
                best, what = float(d.min()), f"{self._body(int(i))} and the body"
        return best, what

    def _body(self, sphere: int) -> str:
        bid = int(self.rig.spheres.body_ids[sphere])
        return mujoco.mj_id2name(self.rig.mj_model, mujoco.mjtObj.mjOBJ_BODY, bid) or str(bid)

    def check(self, q: np.ndarray, what: str = "commanded pose") -> None:
        """Raise :class:`SafetyError` when ``q`` overlaps more than the tolerance."""
        self.checks += 1
        gap, parts = self.clearance(q)
        if gap < -self.tolerance:
            self.refusals += 1
            raise SafetyError(
                f"shadow: the {what} puts {parts} {-1e3 * gap:.1f} mm into each other; not sent"
            )
