"""IK solvers built once per run and shared by the actions that need the same problem."""

from __future__ import annotations

from collections.abc import Sequence

from robodress.ik import IKSettings, IKSolver, IKTerms
from robodress.model import RigModel


class SolverCache:
    """Builds each (effectors, active joints, terms) IK problem once (CasADi graphs are costly)."""

    def __init__(self, rig: RigModel, max_obstacles: int = 0) -> None:
        self.rig = rig
        self.max_obstacles = max_obstacles
        self._solvers: dict[tuple, IKSolver] = {}

    def get(
        self,
        effectors: Sequence[str],
        active_joints: Sequence[int],
        terms: IKTerms,
        settings: IKSettings | None = None,
    ) -> IKSolver:
        """The solver of this problem, built on first use."""
        terms = IKTerms(**{**terms.__dict__, "max_obstacles": self.max_obstacles})
        key = (tuple(effectors), tuple(int(j) for j in active_joints), terms, settings)
        if key not in self._solvers:
            self._solvers[key] = IKSolver(self.rig, effectors, active_joints, terms, settings)
        return self._solvers[key]
