"""Collision-free IK (the seed's Equation IK with orientation, stretch and anchor terms).

Build an :class:`IKSolver` once per effector set, active joints and terms; call
:meth:`IKSolver.solve` with an :class:`IKRequest` each tick or keyframe. Every
:class:`IKResult` pose is re-checked against the bounds, the speed window and the
sphere separation with MuJoCo's FK before it is returned.
"""

from robodress.ik.check import CheckReport, PoseChecker
from robodress.ik.problem import IKProblem
from robodress.ik.solve import IKSolver, NoSafePoseError
from robodress.ik.terms import IKRequest, IKResult, IKSettings, IKTerms

__all__ = [
    "CheckReport",
    "IKProblem",
    "IKRequest",
    "IKResult",
    "IKSettings",
    "IKSolver",
    "IKTerms",
    "NoSafePoseError",
    "PoseChecker",
]
