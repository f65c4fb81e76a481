"""Dressing metrics, defined as the dressing literature does so numbers compare.

- ``whole_arm_ratio``: the armhole loop's centroid projected onto the
  wrist-elbow-shoulder polyline; arc length from the wrist over the polyline's
  length, clamped to [0, 1] (One Policy to Dress Them All, RSS 2023).
- ``upper_arm_ratio``: the same on the elbow-shoulder segment.
- ``sleeve_on_arm_m``: the arc length itself [m] (Assistive Gym's dressing reward;
  success there at >= 0.4 m on an adult arm).
- Failure classes: :data:`FAILURES` (Kapusta et al.'s miss / caught, plus ours).
- Safety: measured joint speed over the limit, from consecutive measured positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robodress.cloth import dressed_ratio, limb_progress

FAILURES = (
    "miss",
    "caught",
    "pierced",
    "wrong opening",
    "grip lost",
    "blocked",
    "IK or planning failure",
    "sim diverged",
    "timeout",
)
SPEED_TOLERANCE = 1.02  # a tick counts as a violation above 102 % of a joint's limit


def whole_arm_ratio(feature_points: np.ndarray, polyline: np.ndarray) -> float:
    """Dressed fraction of the wrist-elbow-shoulder polyline, in [0, 1]."""
    return dressed_ratio(feature_points, polyline)


def upper_arm_ratio(feature_points: np.ndarray, polyline: np.ndarray) -> float:
    """Dressed fraction of the elbow-shoulder segment (the polyline's last two points)."""
    return dressed_ratio(feature_points, polyline[-2:])


def sleeve_on_arm(feature_points: np.ndarray, polyline: np.ndarray) -> float:
    """Sleeve-on-arm distance [m] from the wrist (Assistive Gym), clamped at >= 0."""
    return max(limb_progress(feature_points, polyline), 0.0)


def loop_winding(loop_points: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """How many times a closed loop winds around the line through segment a -> b.

    The loop is projected onto the plane perpendicular to the segment and its angle
    around the line is unwrapped: 1.0 (or -1.0) means the loop goes once around the
    limb, whatever its shape, so a crumpled armhole still counts as encircling the arm.
    """
    d = b - a
    d = d / np.linalg.norm(d)
    e1 = np.cross(d, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(d, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    rel = loop_points - a
    angles = np.arctan2(rel @ e2, rel @ e1)
    steps = np.diff(np.append(angles, angles[0]))
    steps = (steps + np.pi) % (2 * np.pi) - np.pi
    return float(steps.sum() / (2 * np.pi))


def encircles(loop_points: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the loop winds once around segment a -> b with its centre along the segment."""
    d = b - a
    t = float((loop_points.mean(axis=0) - a) @ d / (d @ d))
    return 0.0 <= t <= 1.0 and abs(loop_winding(loop_points, a, b)) > 0.5


@dataclass(frozen=True)
class SpeedReport:
    """Measured joint speeds against their limits.

    Attributes:
        violations: Ticks where some joint's measured speed exceeded 102 % of its limit.
        max_ratio: Largest measured speed / limit over all ticks and joints.
        worst_joint: Index of the joint with ``max_ratio``.
    """

    violations: int
    max_ratio: float
    worst_joint: int


def speed_report(q_measured: np.ndarray, v_max: np.ndarray, dt: float) -> SpeedReport:
    """Speeds |q[k] - q[k-1]| / dt of a measured trajectory (shape (T, nq)) against ``v_max``.

    ``v_max`` is one limit per joint (nq,) or one per step (T - 1, nq) (a changing scale).
    """
    if len(q_measured) < 2:
        return SpeedReport(0, 0.0, 0)
    ratio = np.abs(np.diff(q_measured, axis=0)) / dt / v_max
    per_tick = ratio.max(axis=1)
    worst = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return SpeedReport(int(np.sum(per_tick > SPEED_TOLERANCE)), float(ratio.max()), int(worst[1]))
