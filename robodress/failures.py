"""The failure classes: one list for the actions, the controller, the metrics and the docs.

Kapusta et al.'s outcomes (miss, caught) plus the ways a robodress run can end short.
A :class:`Failure` is a string (its value is what the tick log, the JSON summaries and
the verdict show). :func:`failure_of` classes an error a run stopped on.
"""

from __future__ import annotations

from enum import StrEnum

from robodress.errors import HardwareError, IKError, PlanningError, SafetyError, SimulationError


class Failure(StrEnum):
    """Why a trial or a run did not dress the limb."""

    MISS = "miss"  # the hand never went through the opening / the opening never on the limb
    CAUGHT = "caught"  # on the limb, but stuck short of the required ratio
    PIERCED = "pierced"  # a cloth edge ran through a limb
    FOLDED = "folded"  # the opening was on the limb and came off it (folded, fell)
    OFF_THE_END = "off the end"  # the opening went on past the shoulder
    BLOCKED = "blocked"  # the rig refused or could not make the commanded motion
    PLANNING = "IK or planning failure"
    SIM_DIVERGED = "sim diverged"
    TIMEOUT = "timeout"  # an action ran over its time budget
    OVERRUN = "overrun"  # control ticks kept missing their period
    HARDWARE_FAULT = "hardware fault"
    SAFETY_STOP = "safety stop"
    ERROR = "error"  # any other error the run stopped on


def failure_of(exc: BaseException) -> Failure:
    """The failure class of an error a run stopped on."""
    if isinstance(exc, SimulationError):
        return Failure.SIM_DIVERGED
    if isinstance(exc, (IKError, PlanningError)):
        return Failure.PLANNING
    if isinstance(exc, HardwareError):
        return Failure.HARDWARE_FAULT
    if isinstance(exc, SafetyError):
        return Failure.SAFETY_STOP
    return Failure.ERROR
