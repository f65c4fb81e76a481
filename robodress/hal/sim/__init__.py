"""The MuJoCo twin: the garment as real cloth (a flex), grip and release, a depth camera.

``build_scene(params) -> SimScene`` assembles and settles a scene (``sleeve`` or
``assist``); ``SimBackend(scene)`` implements the HAL on it.
"""

from robodress.hal.sim.backend import SimBackend
from robodress.hal.sim.contacts import ClothContacts
from robodress.hal.sim.params import SCENE_NAMES, SceneParams
from robodress.hal.sim.scene import SimScene, build_scene

__all__ = ["SCENE_NAMES", "ClothContacts", "SceneParams", "SimBackend", "SimScene", "build_scene"]
