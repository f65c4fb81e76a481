"""Validation of an :class:`~robodress.ik.terms.IKRequest` into the numbers a solve uses.

Bad input is an :class:`~robodress.errors.IKError` whose message names the field:
a NaN or infinite target never reaches the optimiser.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robodress.errors import IKError
from robodress.ik.terms import IKRequest
from robodress.model.rig import RigModel


@dataclass(frozen=True)
class Prepared:
    """A validated request.

    Attributes:
        targets: Effector targets [m], shape (ne, 3).
        q_n: The last command [rad], shape (nq,).
        q_ref: Reference pose [rad], shape (nq,).
        lower: Bounds of the answer [rad], shape (nq,): the box (inside the limits), or
            the joint limits when there is no speed window.
        upper: Shape (nq,) [rad].
        q_hold: ``q_n`` clipped into the bounds; held joints take these values [rad].
        speed: A speed window applies (a box was given).
        obstacles: Obstacle spheres ``(x, y, z, r)`` [m], shape (k, 4).
        q_init: Start of the iteration, clipped into the bounds [rad], shape (nq,).
    """

    targets: np.ndarray
    q_n: np.ndarray
    q_ref: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    q_hold: np.ndarray
    speed: bool
    obstacles: np.ndarray
    q_init: np.ndarray


def finite(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float array of ``shape`` with finite entries, else :class:`IKError`."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise IKError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise IKError(f"{name} is not finite: {arr.tolist()}")
    return arr


def unit(name: str, value: object) -> np.ndarray:
    """``value`` (3,) normalised; :class:`IKError` when not finite or zero."""
    v = finite(name, value, (3,))
    n = float(np.sqrt(v @ v))
    if n < 1e-9:
        raise IKError(f"{name} must be a non-zero direction, got {v.tolist()}")
    return v / n


def prepare(
    rig: RigModel,
    effectors: list[str],
    req: IKRequest,
    max_obstacles: int,
    joint_tol: float,
) -> Prepared:
    """Check shapes and finiteness of a request and derive its bounds.

    Raises:
        IKError: A field is malformed, not finite, or the box does not lie in the
            speed window around ``q_n`` (the box must come from the last command).
    """
    nq, ne = rig.nq, len(effectors)
    targets = np.asarray(req.targets, dtype=float)
    if targets.shape == (3,) and ne == 1:
        targets = targets[None, :]
    if targets.shape != (ne, 3):
        raise IKError(f"targets must have shape ({ne}, 3) for effectors {effectors}")
    if not np.isfinite(targets).all():
        bad = [e for e, t in zip(effectors, targets) if not np.isfinite(t).all()]
        raise IKError(f"target of effector {bad[0]!r} is not finite: {targets.tolist()}")
    q_n = finite("q_n", req.q_n, (nq,))
    q_ref = q_n if req.q_ref is None else finite("q_ref", req.q_ref, (nq,))
    speed = req.box is not None
    if req.box is not None:
        lower = np.maximum(finite("box.lower", req.box.lower, (nq,)), rig.q_min)
        upper = np.minimum(finite("box.upper", req.box.upper, (nq,)), rig.q_max)
        window = rig.v_max * rig.control_dt + joint_tol
        q_c = np.minimum(np.maximum(q_n, rig.q_min), rig.q_max)
        if (lower > upper).any() or (lower < q_c - window).any() or (upper > q_c + window).any():
            raise IKError(
                "box must be non-empty and lie in the speed window around q_n: pass the last "
                "command as q_n and backend.command_box() as box (or box=None for keyframes)"
            )
    else:
        lower, upper = rig.q_min, rig.q_max
    q_hold = np.minimum(np.maximum(q_n, lower), upper)
    q_init = q_n if req.q_init is None else finite("q_init", req.q_init, (nq,))
    q_init = np.minimum(np.maximum(q_init, lower), upper)
    obstacles = np.zeros((0, 4))
    if req.obstacles is not None:
        obstacles = np.asarray(req.obstacles, dtype=float).reshape(-1, 4)
        if len(obstacles) > max_obstacles:
            raise IKError(
                f"{len(obstacles)} obstacle spheres given, the solver was built for "
                f"IKTerms.max_obstacles={max_obstacles}"
            )
        if not np.isfinite(obstacles).all() or (obstacles[:, 3] < 0).any():
            raise IKError("obstacle spheres must be finite with radius >= 0")
    return Prepared(targets, q_n, q_ref, lower, upper, q_hold, speed, obstacles, q_init)
