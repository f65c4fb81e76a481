"""Backends that the HAL contract suite runs against.

Each entry maps a name to a factory ``(rig) -> (backend, settle_ticks)``: an
unconnected backend on the reference rig and how many control ticks it needs to
reach a small commanded move (0 for the exact kinematic backend). Each backend's
own package adds its factory here.
"""

from __future__ import annotations

from collections.abc import Callable

from robodress.hal.base import Backend
from robodress.hal.kinematic import KinematicBackend
from robodress.model import RigModel

BackendFactory = Callable[[RigModel], tuple[Backend, int]]


def _kinematic(rig: RigModel) -> tuple[Backend, int]:
    return KinematicBackend(rig), 1


def _sim(rig: RigModel) -> tuple[Backend, int]:
    from robodress.hal.sim import SceneParams, SimBackend, build_scene

    # A coarse sleeve keeps the suite fast; the twin's own tests cover real resolutions.
    scene = build_scene(SceneParams(n_vertices=120, settle_time=0.5), rig=rig)
    return SimBackend(scene), 15


def _dynamixel(rig: RigModel) -> tuple[Backend, int]:
    from robodress.hal.dynamixel.emulator.rig import shared_emulated_backend

    # The real dynamixel-sdk on an emulated Protocol 2.0 bus (one per test process).
    return shared_emulated_backend(rig), 5


BACKEND_FACTORIES: dict[str, BackendFactory] = {
    "kinematic": _kinematic,
    "sim": _sim,
    "dynamixel": _dynamixel,
}
