"""Traversal planning: RRT-Connect on certified sphere collision checks, then smoothing and timing.

:func:`plan_path` plans a collision-free joint path for a subset of the rig's
joints; :func:`time_parameterize` times it within each joint's speed and
acceleration limits at the control rate.
"""

from robodress.planning.collision import ObstacleSpheres, SphereChecker
from robodress.planning.motion import MotionChecker
from robodress.planning.planner import (
    JointPath,
    PlannerSettings,
    make_checker,
    make_chord_check,
    plan_path,
    plan_trajectory,
)
from robodress.planning.rrt_connect import PlanStatus, RRTResult, rrt_connect
from robodress.planning.timing import Trajectory, time_parameterize

__all__ = [
    "JointPath",
    "MotionChecker",
    "ObstacleSpheres",
    "PlanStatus",
    "PlannerSettings",
    "RRTResult",
    "SphereChecker",
    "Trajectory",
    "make_checker",
    "make_chord_check",
    "plan_path",
    "plan_trajectory",
    "rrt_connect",
    "time_parameterize",
]
