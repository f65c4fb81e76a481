"""Resolve a task against the rig and the scene before anything is built or moved.

:func:`check_task` refuses, with a :class:`~robodress.errors.ConfigError` naming the
task file, the field and the valid choices, every name that does not resolve and
every pose outside the joint ranges; :func:`check_resolution` holds a resolution
given on the command line to the task file's bounds. Both run before a twin scene is
compiled or a servo port opened, against :func:`task_world` (the garment template
and the body, no MuJoCo scene).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import ValidationError

from robodress.control import tasks
from robodress.control.world import World, capsule_spheres
from robodress.errors import ConfigError, OptionError
from robodress.model import RigModel
from robodress.planning import ObstacleSpheres


def task_world(task: tasks.Task) -> World:
    """The world a task names things in, without a scene: the garment template and the body.

    Cheap (no MuJoCo scene is compiled or settled): a task is checked against it before
    any scene is built or port opened, and hardware sessions without the twin act in it.
    """
    from robodress.cloth import make_sleeve  # noqa: PLC0415 - the garment only where needed
    from robodress.hal.sim.mannequin import Mannequin  # noqa: PLC0415
    from robodress.hal.sim.scenes import layout  # noqa: PLC0415

    g = task.garment
    world = World(
        garment=make_sleeve(
            g.radius, g.length, n_vertices=g.n_vertices, interior_depth=g.interior_depth
        )
    )
    if layout(task.scene).has_mannequin:
        m = Mannequin()
        world.body_points = {f"mannequin_{k}": np.asarray(v) for k, v in m.points().items()}
        world.body_capsules = [(c.p0, c.p1, c.radius) for c in m.capsules()]
        world.obstacles = ObstacleSpheres(*capsule_spheres(world.body_capsules))
    return world


def check_task(task: tasks.Task, path: Path | None, rig: RigModel) -> None:
    """Resolve every name and value of ``task`` against the rig and the scene, or refuse.

    Effectors, stretch anchors (rig sites), grips (effector with a gripper, a grip the
    scene builds), garment features, drag nodes and the success limb (rig joints or
    body points), and poses (rig joints, values inside the joints' ranges: a pose
    outside is refused, never clipped), against the scene of :func:`task_world`.

    Raises:
        ConfigError: Naming the file and the field, with the valid choices.
    """
    from robodress.hal.sim.scenes import layout  # noqa: PLC0415

    world = task_world(task)

    def fail(field_: str, msg: str, choices=None) -> None:
        raise ConfigError(path, field_, msg, choices)

    for name, pose in task.poses.items():
        for joint, value in pose.items():
            where = f"poses.{name}.{joint}"
            if joint not in rig.joint_names:
                fail(where, "unknown joint", rig.joint_names)
            j = rig.joints[rig.joint_index(joint)]
            if not j.lower <= value <= j.upper:
                fail(where, f"{value:g} rad lies outside the joint's range "
                     f"[{j.lower:g}, {j.upper:g}]")
    features = list(world.garment.features) if world.garment is not None else []
    nodes = [*rig.joint_names, *world.body_points]
    sites = [rig.mj_model.site(i).name for i in range(rig.mj_model.nsite)]
    held = layout(task.scene)
    built = {(held.effector, held.feature)}  # the one grip the twin's scene declares

    def check_effector(where: str, name: str, gripper: bool = False) -> None:
        if name not in rig.effectors:
            fail(where, f"unknown effector {name!r}", rig.effectors)
        if gripper and rig.effectors[name].gripper_joint is None:
            with_gripper = [e for e, eff in rig.effectors.items() if eff.gripper_joint is not None]
            fail(where, f"{name} has no gripper", with_gripper)

    def check_feature(where: str, name: str) -> None:
        if name not in features:
            fail(where, f"unknown garment feature {name!r}", features)

    def check_grip(where: str, effector: str, feature: str) -> None:
        check_effector(f"{where}.effector", effector, gripper=True)
        check_feature(f"{where}.feature", feature)
        if (effector, feature) not in built:
            fail(where, f"the {task.scene} scene builds only the grip of {held.feature} "
                 f"by {held.effector}, not {feature} by {effector}")

    for i, g in enumerate(task.grips):
        check_grip(f"grips[{i}]", g.effector, g.feature)
    for i, a in enumerate(task.actions):
        where = f"actions[{i}]"
        if a.type == "grip":
            check_grip(where, a.effector, a.feature)
            continue
        if hasattr(a, "effector"):
            check_effector(f"{where}.effector", a.effector, gripper=a.type == "release")
        if getattr(a, "anchor", None) is not None and a.anchor not in sites:
            fail(f"{where}.anchor", f"unknown site {a.anchor!r}", sites)
        for attr in ("feature", "target", "offset_from"):
            value = getattr(a, attr, None)
            if value is not None:
                check_feature(f"{where}.{attr}", value)
        for k, node in enumerate(getattr(a, "along", [])):
            if node not in nodes:
                fail(f"{where}.along[{k}]", f"unknown path node {node!r}", nodes)
    check_feature("success.feature", task.success.feature)
    for k, node in enumerate(task.success.limb):
        if node not in nodes:
            fail(f"success.limb[{k}]", f"unknown limb point {node!r}", nodes)


def check_resolution(task: tasks.Task, n_vertices: int | None, field_: str = "--vertices") -> None:
    """Refuse a garment resolution outside the bounds a task file has (``garment.n_vertices``).

    Raises:
        OptionError: Naming ``field_`` (the option that gave it).
    """
    if n_vertices is None:
        return
    try:
        tasks.GarmentSpec.model_validate({**task.garment.model_dump(), "n_vertices": n_vertices})
    except ValidationError as exc:
        raise OptionError(field_, exc.errors()[0]["msg"]) from None


__all__ = ["check_resolution", "check_task", "task_world"]
