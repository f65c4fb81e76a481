"""Hardware abstraction layer: one contract (:mod:`robodress.hal.base`), several backends.

Backends: :class:`~robodress.hal.kinematic.KinematicBackend` (reference, commands
applied exactly), the MuJoCo twin (``robodress.hal.sim``) and Dynamixel servos
(``robodress.hal.dynamixel``). A backend is always chosen explicitly.
"""

from robodress.hal.base import Backend, ClothObservation, CommandReport, JointState

__all__ = ["Backend", "ClothObservation", "CommandReport", "JointState"]
