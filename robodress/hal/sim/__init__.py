"""The MuJoCo twin: the garment as real cloth (a flex), grip and release, a depth camera.

``build_scene(params) -> SimScene`` assembles and settles a scene (``sleeve`` or
``assist``, see :mod:`robodress.hal.sim.scenes`); ``SimBackend(scene)`` implements the
HAL on it; ``SimBackend.depth_camera()`` is its depth camera; :mod:`.video` and
:mod:`.viewers` let people watch.

Physics choices (measured, see ``benchmarks/README.md`` and the project's FACTS):

- Cloth: ``flexcomp type="mesh" dim="2"`` from the garment's OBJ (vertex order kept),
  edge equalities (``solref`` 0.01 s) and no bending or shell elasticity (shell
  elasticity needs the discrete integrator and is 2-4x slower); 30 g, contact
  thickness 4 mm, light vertex damping.
- Integrator ``implicitfast``, solver CG, elliptic friction cones, timestep 2 ms
  (at most 4 ms: the cloth tunnels into a 4 cm capsule at 8 ms).
- Contact: the flex has contype 4 / conaffinity 0, so it touches the rig's "collision"
  capsules (conaffinity 4) and the static body parts, not itself (self-collision is an
  option); its friction (0.5) wins by priority. Never ``passive`` flex contact (it is
  frictionless).
- Grip: one ``connect`` equality per declared vertex to the gripper body, compiled in,
  switched with ``eq_active``; the anchor is the vertex's place in the gripper frame
  at the moment of the grip (the seed's grip).
- The rig's links are gravity-compensated (a servo's integral term holds the arm) and
  their position actuators follow a setpoint ramped at the joint's speed limit.
- Any MuJoCo warning, non-finite or runaway state raises ``SimulationError``.
"""

from robodress.hal.sim.backend import SimBackend
from robodress.hal.sim.contacts import ClothContacts
from robodress.hal.sim.params import SCENE_NAMES, SceneParams
from robodress.hal.sim.scene import SimScene, build_scene

__all__ = ["SCENE_NAMES", "ClothContacts", "SceneParams", "SimBackend", "SimScene", "build_scene"]
