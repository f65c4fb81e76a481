"""The independent re-check of every IK answer, with MuJoCo's FK (not the solver's CasADi graph).

A pose passes when it is finite, inside the joint limits and the request's box
(and, for a tick, the speed window ``|q - q_n| <= v_max * dt``), and every checked
sphere pair (rig pairs involving a moving sphere, plus moving spheres against the
obstacles) is separated.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from robodress.ik.problem import site_id
from robodress.model.rig import RigModel


@dataclass(frozen=True)
class CheckReport:
    """Outcome of :meth:`PoseChecker.check`.

    Attributes:
        ok: The pose is safe.
        reason: What failed ("" when ok).
        residual: Largest effector position error [m] (inf when not finite).
        errors: Position error of each effector [m], shape (ne,).
        min_clearance: Smallest sphere surface distance over the checked pairs [m].
        anchor_error: Distance of the anchor site from its position [m] (0 without one).
    """

    ok: bool
    reason: str
    residual: float
    errors: np.ndarray
    min_clearance: float
    anchor_error: float = 0.0


class PoseChecker:
    """Checks poses of one rig against bounds, speed window and sphere separation.

    It runs ``mj_kinematics`` on its own ``MjData``, so it shares nothing with the
    solver's CasADi graph or with a simulation.

    Args:
        rig: The rig.
        effectors: Effector sites whose target errors are measured.
        pairs: Rig sphere index pairs to check, shape (np, 2).
        moving_spheres: Sphere indices checked against obstacles, shape (nm,).
        joint_tol: Tolerance on bounds and speed [rad].
        sphere_tol: Tolerated penetration [m].
        anchor_site: Site whose displacement is measured, or None.
    """

    def __init__(
        self,
        rig: RigModel,
        effectors: list[str],
        pairs: np.ndarray,
        moving_spheres: np.ndarray,
        joint_tol: float,
        sphere_tol: float,
        anchor_site: str | None = None,
    ) -> None:
        self.rig = rig
        self.anchor_id = None if anchor_site is None else site_id(rig, anchor_site)
        self.model = rig.mj_model
        self.data = mujoco.MjData(self.model)
        self.site_ids = np.array([site_id(rig, e) for e in effectors], dtype=int)
        self.pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
        self.moving = np.asarray(moving_spheres, dtype=int)
        r = rig.spheres.radii
        self._reach = r[self.pairs[:, 0]] + r[self.pairs[:, 1]]
        self._geoms = rig.spheres.geom_ids
        self._q_lo = rig.q_min - joint_tol
        self._q_hi = rig.q_max + joint_tol
        self._window = rig.v_max * rig.control_dt + joint_tol
        self.joint_tol = joint_tol
        self.sphere_tol = sphere_tol

    def _kinematics(self, q: np.ndarray) -> None:
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)

    def site_position(self, q: np.ndarray, site: str) -> np.ndarray:
        """World position of a site at ``q`` [m], shape (3,)."""
        self._kinematics(q)
        return self.data.site_xpos[site_id(self.rig, site)].copy()

    def clearances(self, q: np.ndarray, obstacles: np.ndarray | None) -> np.ndarray:
        """Surface distances of every checked pair at ``q`` [m], shape (np + nm * k,)."""
        self._kinematics(q)
        return self._clearances(obstacles)

    def _clearances(self, obstacles: np.ndarray | None) -> np.ndarray:
        c = self.data.geom_xpos[self._geoms]
        d = np.linalg.norm(c[self.pairs[:, 0]] - c[self.pairs[:, 1]], axis=1) - self._reach
        if obstacles is None or len(obstacles) == 0:
            return d
        cm = c[self.moving]
        rm = self.rig.spheres.radii[self.moving]
        gap = np.linalg.norm(cm[:, None, :] - obstacles[None, :, :3], axis=2)
        # Obstacle-major, like IKProblem.obstacle_rows.
        return np.concatenate([d, (gap - rm[:, None] - obstacles[None, :, 3]).T.ravel()])

    def check(
        self,
        q: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        q_n: np.ndarray | None,
        targets: np.ndarray,
        obstacles: np.ndarray | None,
        anchor: np.ndarray | None = None,
    ) -> CheckReport:
        """Check a full pose.

        Args:
            q: The pose [rad], shape (nq,).
            lower: Lower bound the answer must respect [rad], shape (nq,).
            upper: Upper bound [rad], shape (nq,).
            q_n: The last command when a speed window applies, else None.
            targets: Effector targets [m], shape (ne, 3).
            obstacles: Obstacle spheres ``(x, y, z, r)``, shape (k, 4), or None.
            anchor: Where the anchor site should be [m], shape (3,), or None.
        """
        ne = len(self.site_ids)
        if q.shape != (self.rig.nq,) or not np.isfinite(q).all():
            inf = float("inf")
            return CheckReport(False, "pose is not finite", inf, np.full(ne, inf), -inf)
        tol = self.joint_tol
        problems = []
        if (q < self._q_lo).any() or (q > self._q_hi).any():
            bad = np.flatnonzero((q < self._q_lo) | (q > self._q_hi))
            problems.append(f"joint limits broken at joints {bad.tolist()}")
        if (q < lower - tol).any() or (q > upper + tol).any():
            bad = np.flatnonzero((q < lower - tol) | (q > upper + tol))
            problems.append(f"outside the command box at joints {bad.tolist()}")
        if q_n is not None:
            step = np.abs(q - np.minimum(np.maximum(q_n, self.rig.q_min), self.rig.q_max))
            if (step > self._window).any():
                bad = np.flatnonzero(step > self._window)
                problems.append(f"speed limit broken at joints {bad.tolist()}")
        self._kinematics(q)
        gaps = self._clearances(obstacles)
        min_gap = float(gaps.min()) if len(gaps) else float("inf")
        if min_gap < -self.sphere_tol:
            problems.append(f"spheres overlap by {-min_gap * 1e3:.2f} mm")
        errors = np.linalg.norm(self.data.site_xpos[self.site_ids] - targets, axis=1)
        residual = float(errors.max()) if ne else 0.0
        anchor_error = 0.0
        if anchor is not None and self.anchor_id is not None:
            anchor_error = float(np.linalg.norm(self.data.site_xpos[self.anchor_id] - anchor))
        ok, reason = not problems, "; ".join(problems)
        return CheckReport(ok, reason, residual, errors, min_gap, anchor_error)
