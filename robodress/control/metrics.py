"""Dressing metrics, defined as the dressing literature does so numbers compare.

- The opening is on the limb only if its loop links the limb's axis (hand tip - wrist -
  elbow - shoulder, run on far past both ends): see :mod:`robodress.cloth.limb_link`.
- ``whole_arm_ratio``: arc length from the wrist to where the axis crosses the opening,
  over wrist to shoulder (One Policy to Dress Them All, RSS 2023), unclamped: above 1
  past the shoulder; 0 when the opening is not on the limb.
- ``upper_arm_ratio``: the same from the elbow, over elbow to shoulder.
- ``sleeve_on_arm_m``: the arc length itself [m] (Assistive Gym's dressing reward;
  success there at >= 0.4 m on an adult arm).
- Failure classes: :class:`~robodress.failures.Failure`, one list for the actions, the
  controller, the metrics, the evaluation and the docs.
- Safety: measured joint speed over the limit, from consecutive measured positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robodress.cloth.limb_link import OFF_THE_END, LimbLink
from robodress.failures import Failure

SPEED_TOLERANCE = 1.02  # a tick counts as a violation above 102 % of a joint's limit


def dressing_verdict(
    link: LimbLink,
    ever_linked: bool,
    pierced: bool,
    hand_crossed: bool,
    min_whole_arm_ratio: float,
    feature: str = "opening",
) -> tuple[Failure | None, str]:
    """The failure class of a trial that ran to its end, or None when the limb is dressed.

    Args:
        link: Where the opening sits on the limb at the end.
        ever_linked: The opening was on the limb at some earlier tick.
        pierced: A cloth edge ran through a limb at some tick.
        hand_crossed: The hand went through the opening during alignment (True when the
            task does not require it).
        min_whole_arm_ratio: The task's threshold.
        feature: The opening's name, for the reason.
    """
    if pierced:
        return Failure.PIERCED, "a cloth edge ran through a limb"
    if not hand_crossed:
        return Failure.MISS, f"the hand never crossed the {feature}"
    if not link.linked:
        if ever_linked:
            return Failure.FOLDED, (
                f"the {feature} no longer goes around the limb (linking number {link.linking}; "
                "it did earlier)"
            )
        return Failure.MISS, f"the {feature} never went around the limb"
    if link.off_the_end:
        return Failure.OFF_THE_END, (
            f"the {feature} sits {link.past_shoulder * 100:.1f} cm past the shoulder "
            f"(limit {OFF_THE_END * 100:.0f} cm)"
        )
    if link.whole_arm_ratio < min_whole_arm_ratio:
        return Failure.CAUGHT, (
            f"whole-arm ratio {link.whole_arm_ratio:.2f} < {min_whole_arm_ratio:.2f}"
        )
    return None, ""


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
