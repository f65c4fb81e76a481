"""What the IK optimises and what one call asks for: plain data, no solver code.

:class:`IKTerms` fixes the structure of a problem (which terms exist, how many
obstacle spheres it can take) and its weights; it is given once, when an
:class:`~robodress.ik.solve.IKSolver` is built. :class:`IKRequest` is one call:
targets, the last command ``q_n``, the bounds and the directions. :class:`IKResult`
is the checked answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robodress.safety import CommandBox


@dataclass(frozen=True)
class IKTerms:
    """Terms and weights of the seed's collision-free IK (Equation IK and its extras).

    The cost is ``sum_j w_j (q_j - q_ref_j)^2 + position_weight * sum_e ||p_e(q) - p_e^*||^2
    + orientation_weight * E_orientation + stretch_weight * E_stretch``, subject to the
    bounds, the sphere separation and, with an anchor, ``p_anchor(q) = p_anchor^n``.
    The positions are the seed's equality constraints written as a heavily
    penalised slack, so an unreachable target yields the feasible pose closest to it
    instead of a failure.

    Attributes:
        joint_weight: ``W``, one value or one per active joint in ascending joint
            index order (``IKSolver.active``) [1/rad^2].
        position_weight: Penalty on the effector position error [1/m^2].
        orientation_weight: Weight of ``E_orientation = 1 - d^T r(q)``; 0 leaves the term out.
        orientation_effector: Effector whose centre-to-tip axis ``r`` turns toward ``d``
            (default: the first effector).
        stretch_weight: Weight of ``E_stretch = sum_i 1 - d_stretch^T r_i(q)``; 0 leaves it out.
        stretch_effector: Effector whose limb stretches (default: the first effector); ``r_i``
            is the longest capsule axis of each limb body moved by an active joint.
        anchor_site: Site held in place (the seed's anchor node, an equality
            constraint), or None.
        max_obstacles: How many static obstacle spheres a request may pass.
    """

    joint_weight: float | tuple[float, ...] = 1.0
    position_weight: float = 1e8
    orientation_weight: float = 0.0
    orientation_effector: str | None = None
    stretch_weight: float = 0.0
    stretch_effector: str | None = None
    anchor_site: str | None = None
    max_obstacles: int = 0


@dataclass(frozen=True)
class IKSettings:
    """Numerical settings of the sequential QP.

    Attributes:
        max_iterations: QP steps per solve.
        trust_radius: Initial and largest step per joint [rad].
        step_tol: An accepted step shorter than this ends the solve [rad] (the step is
            taken; the position error left after it is second order in its length).
        reach_tol: A target is reached when every effector is this close [m].
        joint_tol: Tolerance of the bound re-check [rad].
        sphere_tol: Tolerated sphere penetration in the re-check [m].
        activation_margin: A sphere pair enters the QP when it could come this close
            within the current step box [m].
        restarts: For solves without a speed window whose target is not reached from
            ``q_init``: how many further starts to try, taken from a library of
            collision-free poses whose effectors lie nearest to the target.
        seed_library: Number of poses in that library (built once per solver).
        jit: Compile the linearisation to C (needs a C compiler; builds take seconds).
    """

    max_iterations: int = 30
    trust_radius: float = 0.6
    step_tol: float = 5e-3
    reach_tol: float = 1e-4
    joint_tol: float = 1e-6
    sphere_tol: float = 1e-4
    activation_margin: float = 0.02
    restarts: int = 8
    seed_library: int = 256
    jit: bool = False


@dataclass(frozen=True)
class IKRequest:
    """One IK call. All arrays are in the world frame or in rig joint order.

    Attributes:
        targets: Target position of each effector [m], shape (n_effectors, 3), in the
            order the solver was built with (a (3,) array for one effector).
        q_n: The last commanded pose [rad], shape (nq,). Held joints keep these values
            (clipped into the bounds, so the whole answer lies in the box).
        q_ref: Reference pose of the regulariser [rad], shape (nq,); default ``q_n``.
        box: The per-tick box of safe commands (``robodress.safety.command_box``,
            i.e. ``backend.command_box()``), built around ``q_n``; shape (nq,) each. None
            means no speed window: only the joint limits bound the answer (keyframes).
        direction: ``d`` of the orientation term (any length, normalised), shape (3,).
        stretch_direction: ``d_stretch``, shape (3,); default: from the anchor to the
            stretching effector at ``q_n``.
        anchor_position: Where the anchor site must stay [m], shape (3,); default: its
            position at ``q_n``.
        obstacles: Static obstacle spheres as rows ``(x, y, z, radius)`` [m], shape (k, 4),
            ``k <= IKTerms.max_obstacles``.
        q_init: Start of the iteration [rad], shape (nq,); default ``q_n``, which in a
            control loop is the last answer (the warm start).
    """

    targets: np.ndarray
    q_n: np.ndarray
    q_ref: np.ndarray | None = None
    box: CommandBox | None = None
    direction: np.ndarray | None = None
    stretch_direction: np.ndarray | None = None
    anchor_position: np.ndarray | None = None
    obstacles: np.ndarray | None = None
    q_init: np.ndarray | None = None


@dataclass(frozen=True)
class IKResult:
    """A checked IK answer: ``q`` never breaks the bounds or sphere separation.

    Attributes:
        q: The pose to command [rad], shape (nq,).
        reached: Every effector is within ``IKSettings.reach_tol`` of its target (and
            the anchor, if any, within it of its position).
        residual: Largest effector position error, from MuJoCo's FK [m].
        status: ``"solved"`` (the optimiser's pose), ``"held"`` (``q_n`` kept, it was
            safe), ``"recovered"`` (the nearest safe pose to ``q_n`` in the box).
        reason: Why a fallback was used or the target was not reached ("" otherwise).
        iterations: QP steps taken, all starts included.
        min_clearance: Smallest checked sphere surface distance at ``q`` [m].
        anchor_error: Distance of the anchor site from its position, from MuJoCo's FK
            [m] (0 without an anchor).
    """

    q: np.ndarray
    reached: bool
    residual: float
    status: str
    reason: str
    iterations: int
    min_clearance: float
    anchor_error: float = 0.0
