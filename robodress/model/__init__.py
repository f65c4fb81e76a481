"""The rig's kinematic model: one source of truth read from the rig MJCF.

:class:`RigModel` lists joints, limits, effectors, limb capsules and collision
spheres; :class:`MujocoKinematics` gives numeric FK and Jacobians;
:func:`build_casadi_kinematics` generates the same FK as CasADi Functions.
"""

from robodress.model.casadi_fk import CasadiKinematics, build_casadi_kinematics
from robodress.model.kinematics import FKResult, MujocoKinematics
from robodress.model.rig import (
    DEFAULT_RIG_PATH,
    Capsule,
    Effector,
    Joint,
    RigModel,
    SphereSet,
    load_rig,
)

__all__ = [
    "DEFAULT_RIG_PATH",
    "CasadiKinematics",
    "Capsule",
    "Effector",
    "FKResult",
    "Joint",
    "MujocoKinematics",
    "RigModel",
    "SphereSet",
    "build_casadi_kinematics",
    "load_rig",
]
