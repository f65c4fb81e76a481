"""Traversal keyframes (the seed's drag and stretch), then collision-free legs between them.

Targets for the effector come from the dressed limb:

- **drag**: path nodes just off the surface of the limb at its joints (wrist, elbow,
  shoulder): each joint centre moved out by the limb's radius there plus a clearance,
  perpendicular to the limb, toward a chosen side;
- **stretch**: points from the effector along the direction from an anchor node to the
  effector.

Each target becomes a keyframe through a ``solve_keyframe(target, q_seed) -> q`` callable
(the collision-free IK, e.g. a closure over :class:`robodress.ik.IKSolver`), warm-started
from the previous keyframe; :func:`plan_through_keyframes` then plans RRT-Connect legs
between adjacent keyframes and joins them into one :class:`JointPath`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from robodress.errors import PlanningError
from robodress.model.rig import RigModel
from robodress.planning.collision import ObstacleSpheres
from robodress.planning.planner import JointPath, PlannerSettings, plan_path
from robodress.planning.smoothing import path_length

SolveKeyframe = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (target (3,), q_seed) -> q


def drag_nodes(
    joint_points: np.ndarray,
    radii: np.ndarray,
    side: np.ndarray,
    clearance: float,
) -> np.ndarray:
    """Path nodes just off the surface of a limb, one per limb joint.

    Args:
        joint_points: Limb joint centres in order of the drag, e.g. wrist, elbow,
            shoulder [m], shape (k, 3), k >= 2.
        radii: Limb radius at each joint [m], shape (k,).
        side: Direction to pass on (e.g. up, away from the body) [-], shape (3,); its
            part perpendicular to the limb is used at each node.
        clearance: Extra distance from the surface [m] (e.g. the effector's half width).

    Returns:
        Nodes [m], shape (k, 3): each at ``radius + clearance`` from its joint centre,
        perpendicular to the local limb axis.

    Raises:
        PlanningError: ``invalid_input`` when shapes are wrong or ``side`` runs along the limb.
    """
    P = np.asarray(joint_points, dtype=float)
    r = np.asarray(radii, dtype=float)
    side = np.asarray(side, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2 or r.shape != (len(P),) or side.shape != (3,):
        raise PlanningError("invalid_input", "drag needs (k, 3) joint points, k radii, a side (3,)")
    if not (np.isfinite(P).all() and np.isfinite(r).all() and np.isfinite(side).all()):
        raise PlanningError("invalid_input", "drag nodes need finite input")
    axis = np.gradient(P, axis=0)  # central differences: the limb direction at each joint
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    out = np.empty_like(P)
    for i, (p, a) in enumerate(zip(P, axis)):
        n = side - np.dot(side, a) * a
        norm = np.linalg.norm(n)
        if norm < 1e-6:
            raise PlanningError("invalid_input", f"the side runs along the limb at node {i}")
        out[i] = p + (r[i] + clearance) * n / norm
    return out


def stretch_targets(
    anchor: np.ndarray,
    effector: np.ndarray,
    distance: float,
    spacing: float,
    direction: np.ndarray | None = None,
) -> np.ndarray:
    """Effector targets along the stretch direction, beyond the effector's current position.

    Args:
        anchor: Anchor node position [m], shape (3,).
        effector: Current effector position [m], shape (3,).
        distance: How far to stretch [m] (> 0).
        spacing: Largest distance between consecutive targets [m] (> 0).
        direction: Stretch direction, shape (3,); default the seed's, anchor -> effector.

    Returns:
        Targets [m], shape (n, 3); the last is ``effector + distance * d``.
    """
    anchor = np.asarray(anchor, dtype=float)
    effector = np.asarray(effector, dtype=float)
    d = effector - anchor if direction is None else np.asarray(direction, dtype=float)
    norm = float(np.linalg.norm(d))
    if norm < 1e-9 or distance <= 0 or spacing <= 0:
        raise PlanningError(
            "invalid_input", "stretch needs anchor != effector, distance, spacing > 0"
        )
    n = max(1, int(np.ceil(distance / spacing)))
    return effector + np.outer(np.arange(1, n + 1) / n * distance, d / norm)


def solve_keyframes(
    targets: np.ndarray, q_start: np.ndarray, solve_keyframe: SolveKeyframe
) -> list[np.ndarray]:
    """One keyframe per target, each solved from the previous keyframe.

    Args:
        targets: Effector targets [m], shape (n, 3) (or (n, ne, 3) for several effectors).
        q_start: The pose the traversal starts from [rad], shape (nq,).
        solve_keyframe: The collision-free IK: (target, q_seed) -> q (nq,). It should
            raise :class:`robodress.errors.IKError` when it cannot reach a target.
    """
    q = np.asarray(q_start, dtype=float)
    out = []
    for target in np.asarray(targets, dtype=float):
        q = np.asarray(solve_keyframe(target, q), dtype=float)
        if q.shape != np.shape(q_start) or not np.isfinite(q).all():
            raise PlanningError("invalid_input", "solve_keyframe returned a bad pose")
        out.append(q)
    return out


def plan_through_keyframes(
    rig: RigModel,
    q_start: np.ndarray,
    keyframes: Sequence[np.ndarray],
    joints: np.ndarray,
    rng: np.random.Generator,
    obstacles: ObstacleSpheres | None = None,
    settings: PlannerSettings | None = None,
) -> JointPath:
    """Collision-free legs q_start -> keyframe 1 -> ... -> keyframe n, joined into one path.

    Joints outside ``joints`` are held at ``q_start`` (keyframes' values there are ignored).
    The joined path starts at ``q_start`` exactly and passes through every keyframe.

    Raises:
        PlanningError: From the failing leg, its message naming the leg.
    """
    q = np.asarray(q_start, dtype=float)
    joints = np.asarray(joints, dtype=int)
    held = np.setdiff1d(np.arange(rig.nq), joints)
    rows, nodes, raw = [q[None]], 0, 0.0
    for i, key in enumerate(keyframes):
        goal = np.asarray(key, dtype=float).copy()
        goal[held] = q[held]
        try:
            leg = plan_path(
                rig, q, goal, joints=joints, obstacles=obstacles, rng=rng, settings=settings
            )
        except PlanningError as exc:
            raise PlanningError(
                exc.status, f"leg {i + 1}/{len(keyframes)}: {exc}", nodes + exc.nodes
            ) from None
        rows.append(leg.q[1:])
        nodes += leg.nodes
        raw += leg.raw_length
        q = goal
    path = np.concatenate(rows)
    return JointPath(
        path,
        joints,
        nodes,
        raw,
        {"keyframes": len(keyframes), "length": path_length(path[:, joints])},
    )
