"""What the controller knows about the scene besides the rig: garment, geodesics, body.

Built once per run from the task and the scene: the garment template (topology,
features), its two-layer mesh, the precomputed one-sided geodesic distance of each
alignment target, static obstacle spheres (a mannequin arm) and named body points
(the mannequin's wrist, elbow, shoulder) that drag actions and metrics use.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from robodress.cloth import AlignmentGoal, Garment
from robodress.errors import UnknownNameError
from robodress.planning import ObstacleSpheres


def capsule_spheres(
    capsules: list[tuple[np.ndarray, np.ndarray, float]], spacing_ratio: float = 0.75
) -> tuple[np.ndarray, np.ndarray]:
    """Spheres covering capsules (for the IK and the planner): centres (k, 3), radii (k,).

    Spheres of the capsule's radius sit along its axis at most ``spacing_ratio * r``
    apart, so the union's surface dips at most about 0.07 r below the capsule's.
    """
    centers, radii = [], []
    for p0, p1, r in capsules:
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        n = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / (spacing_ratio * r))))
        for t in np.linspace(0.0, 1.0, n + 1):
            centers.append(p0 + t * (p1 - p0))
            radii.append(r)
    return np.array(centers).reshape(-1, 3), np.array(radii)


@dataclass
class World:
    """Scene knowledge shared by the actions.

    Attributes:
        garment: The garment template (vertex order = the cloth observation's).
        goals: The alignment goal finder (two-layer mesh + one-sided geodesic) per target.
        obstacles: Static obstacle spheres for the IK and the planner.
        body_points: Named static body points [m] (mannequin wrist, elbow, shoulder).
        body_capsules: Static body capsules (p0, p1, radius) the cloth must not pierce.
    """

    garment: Garment | None = None
    goals: dict[str, AlignmentGoal] = field(default_factory=dict)
    obstacles: ObstacleSpheres = field(default_factory=ObstacleSpheres.empty)
    body_points: dict[str, np.ndarray] = field(default_factory=dict)
    body_capsules: list[tuple[np.ndarray, np.ndarray, float]] = field(default_factory=list)

    def alignment_goal(self, target: str) -> AlignmentGoal:
        """The goal finder of a target feature, built (geodesics precomputed) on first use."""
        if self.garment is None:
            raise UnknownNameError("garment feature", target, [])
        if target not in self.goals:
            self.garment.feature(target)  # names the garment's features if unknown
            self.goals[target] = AlignmentGoal(self.garment, target)
        return self.goals[target]

    def body_point(self, name: str) -> np.ndarray:
        try:
            return self.body_points[name]
        except KeyError:
            raise UnknownNameError("body point", name, self.body_points) from None

    def obstacle_rows(self, margin: float = 0.0) -> np.ndarray | None:
        """Obstacles as IK rows (x, y, z, r + margin), or None when there are none.

        A margin [m] keeps IK keyframes that far from the body, so the planner (which
        admits no penetration at all) accepts them as start and goal.
        """
        if len(self.obstacles.radii) == 0:
            return None
        return np.column_stack([self.obstacles.centers, self.obstacles.radii + margin])
