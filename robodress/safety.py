"""The one definition of a safe joint command (pure: no I/O, no clock).

Every path that commands a joint goes through here: the IK uses
:func:`command_box` as its bounds, the controller and every HAL backend pass
their targets through :class:`CommandFilter`. A command is safe when it lies in
the per-tick box: the joint limits, intersected with the speed window around the
last command (``q_cmd +- v_max * dt``), the acceleration window around the last
command's velocity, and a braking bound (the joint can still stop at its limit).
Priority when the rules conflict: joint limits, then speed, then acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from robodress.errors import SafetyError

_PIECE_OFFSETS = np.array([-1.0, 0.0, 1.0])


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, all shape (n,).

    Attributes:
        q_min: Lower position limit [rad].
        q_max: Upper position limit [rad].
        v_max: Speed limit [rad/s].
        a_max: Acceleration limit [rad/s^2].
    """

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray

    @classmethod
    def from_rig(cls, rig) -> JointLimits:  # noqa: ANN001 - RigModel, imported lazily elsewhere
        """The limits of a :class:`robodress.model.RigModel`."""
        return cls(rig.q_min.copy(), rig.q_max.copy(), rig.v_max.copy(), rig.a_max.copy())

    def subset(self, idx: np.ndarray) -> JointLimits:
        """Limits of the joints ``idx``."""
        return JointLimits(self.q_min[idx], self.q_max[idx], self.v_max[idx], self.a_max[idx])

    def scaled(self, speed_scale: float) -> JointLimits:
        """Limits with speed scaled by ``speed_scale`` and acceleration by its square."""
        if not 0 < speed_scale <= 1:
            raise SafetyError(f"speed_scale must be in (0, 1], got {speed_scale}")
        return JointLimits(
            self.q_min, self.q_max, self.v_max * speed_scale, self.a_max * speed_scale**2
        )


@dataclass(frozen=True)
class CommandBox:
    """The per-tick box of safe commands [rad], each shape (n,)."""

    lower: np.ndarray
    upper: np.ndarray

    def contains(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))


def braking_speed(distance: np.ndarray, a_max: np.ndarray, dt: float) -> np.ndarray:
    """Largest speed [rad/s] from which a joint stepping every ``dt`` stops within ``distance``.

    Moving at v for this tick and then slowing by q = a_max * dt per tick covers
    f(v) = dt * sum_{k=0..m} (v - k q) with m = floor(v / q); f is piecewise linear,
    so on the piece m the answer is v = d / (dt (m + 1)) + q m / 2. Exact in discrete
    time: the next tick's bound is then exactly v - q, inside the acceleration window.
    """
    q = a_max * dt
    v_cont = a_max * (np.sqrt(dt * dt / 4.0 + 2.0 * distance / a_max) - dt / 2.0)
    base = np.floor(v_cont / q)
    # The three candidate pieces m - 1, m, m + 1 at once (one leading axis).
    m = np.maximum(base + _PIECE_OFFSETS.reshape((3,) + (1,) * np.ndim(base)), 0.0)
    m1, qm = m + 1.0, q * m  # each used twice (products commute exactly)
    v = distance / (dt * m1) + qm / 2.0
    on_piece = (v >= qm - 1e-12) & (v <= m1 * q + 1e-12)
    return np.maximum(0.0, np.where(on_piece, v, 0.0).max(axis=0))


def command_box(
    limits: JointLimits,
    q_cmd: np.ndarray,
    v_cmd: np.ndarray,
    dt: float,
    use_acceleration: bool = True,
) -> CommandBox:
    """The box of next commands reachable safely from the last command.

    Args:
        limits: Joint limits.
        q_cmd: Last commanded position [rad], shape (n,).
        v_cmd: Velocity of the last command, (q_cmd - q_cmd_before) / dt [rad/s], shape (n,).
        dt: Control period [s].
        use_acceleration: Apply the acceleration window (the filter always does; planners
            that only need the limit and speed rules may switch it off).

    Returns:
        The box; it is never empty and always lies inside the joint limits and the
        speed window around ``q_cmd`` (the acceleration window gives way when it conflicts).
    """
    if dt <= 0:
        raise SafetyError(f"control period must be > 0, got {dt}")
    q_min, q_max = limits.q_min, limits.q_max
    # ndarray.clip is np.clip without its dispatch layer (same ufunc, same result).
    q_cmd = np.asarray(q_cmd).clip(q_min, q_max)
    to_max = q_max - q_cmd
    # Velocities allowed by the limits, the speed window and the braking distance.
    v_lo = np.maximum((q_min - q_cmd) / dt, -limits.v_max)
    v_hi = np.minimum(to_max / dt, limits.v_max)
    # Both braking bounds in one call: distance to the upper limit, then to the lower one.
    brake = braking_speed(np.maximum(np.array((to_max, q_cmd - q_min)), 0.0), limits.a_max, dt)
    v_lo = np.minimum(np.maximum(v_lo, -brake[1]), 0.0)
    v_hi = np.maximum(np.minimum(v_hi, brake[0]), 0.0)
    if use_acceleration:
        a_lo = v_cmd - limits.a_max * dt
        a_hi = v_cmd + limits.a_max * dt
        lo = np.maximum(v_lo, a_lo)
        hi = np.minimum(v_hi, a_hi)
        empty = lo > hi
        if np.count_nonzero(empty):  # a third of any()'s cost on small arrays
            # Acceleration gives way: take the end of the limit/speed interval nearest to it.
            lo = np.where(empty, np.where(a_hi < v_lo, v_lo, v_hi), lo)
            hi = np.where(empty, lo, hi)
        v_lo, v_hi = lo, hi
    lower = (q_cmd + v_lo * dt).clip(q_min, q_max)
    upper = (q_cmd + v_hi * dt).clip(q_min, q_max)
    return CommandBox(lower, np.maximum(upper, lower))


@dataclass(frozen=True)
class ClampResult:
    """What the filter did to one target.

    Attributes:
        q: The command to send [rad], shape (n,).
        clipped: Joints whose target was changed, shape (n,) bool.
        held: True when the lag guard held the last command instead.
        reasons: Human-readable notes, one per rule that acted.
    """

    q: np.ndarray
    clipped: np.ndarray
    held: bool
    reasons: tuple[str, ...] = ()


def clamp_to_box(q_target: np.ndarray, box: CommandBox) -> tuple[np.ndarray, np.ndarray]:
    """Clip ``q_target`` into ``box``; returns (q, clipped mask)."""
    q = np.asarray(q_target).clip(box.lower, box.upper)
    return q, np.abs(q - q_target) > 1e-12


def lagging_joints(q_measured: np.ndarray, q_cmd: np.ndarray, lag_bound: np.ndarray) -> np.ndarray:
    """Mask of joints whose measured position trails the command by more than ``lag_bound``."""
    return np.abs(q_measured - q_cmd) > lag_bound


@dataclass
class CommandFilter:
    """Stateful filter that makes every outgoing command safe.

    It remembers the last command and its velocity so each call clamps into the
    current :func:`command_box`; the lag guard holds the last command while the
    measured position trails it by more than ``lag_bound`` (a stalled or
    overloaded joint is not pushed further).

    Attributes:
        limits: Joint limits.
        dt: Control period [s].
        lag_bound: Largest tolerated |measured - commanded| per joint [rad], or None.
    """

    limits: JointLimits
    dt: float
    lag_bound: np.ndarray | None = None
    q_cmd: np.ndarray = field(default=None)  # type: ignore[assignment]
    v_cmd: np.ndarray = field(default=None)  # type: ignore[assignment]
    _prepared: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def reset(self, q: np.ndarray) -> None:
        """Start from a measured pose (at connect, after a stop), at rest."""
        q = np.asarray(q, dtype=float)
        self._check(q, "reset pose")
        self.q_cmd = np.clip(q, self.limits.q_min, self.limits.q_max)
        self.v_cmd = np.zeros_like(self.q_cmd)

    def box(self) -> CommandBox:
        """The box the next command must lie in (the IK's bounds)."""
        if self.q_cmd is None:
            raise SafetyError("the command filter has no start pose: call reset() first")
        return command_box(self.limits, self.q_cmd, self.v_cmd, self.dt)

    def prepare(self) -> None:
        """Compute the next command's box ahead of :meth:`apply` (a speed-up only).

        A backend calls it while a bus transaction is in flight. :meth:`apply` uses that
        box only if none of what it depends on (``limits``, ``dt``, ``q_cmd``,
        ``v_cmd``) has been reassigned since, so the result is the same either way (the
        arrays are never changed in place: every update assigns new ones).
        """
        if self.q_cmd is not None:
            self._prepared = (self.limits, self.dt, self.q_cmd, self.v_cmd, self.box())

    def _next_box(self) -> CommandBox:
        p = self._prepared
        if (p is not None and p[0] is self.limits and p[1] == self.dt and p[2] is self.q_cmd
                and p[3] is self.v_cmd):
            return p[4]
        return self.box()

    def apply(self, q_target: np.ndarray, q_measured: np.ndarray | None = None) -> ClampResult:
        """Make ``q_target`` safe, remember it as the last command and return it.

        Raises:
            SafetyError: ``q_target`` has the wrong shape or is not finite (nothing is commanded).
        """
        q_target = np.asarray(q_target, dtype=float)
        self._check(q_target, "target")
        reasons: list[str] = []
        if q_measured is not None and self.lag_bound is not None:
            lag = lagging_joints(np.asarray(q_measured, dtype=float), self.q_cmd, self.lag_bound)
            if np.count_nonzero(lag):
                trailing = np.flatnonzero(lag).tolist()
                reasons.append(f"lag guard: joints {trailing} trail the command")
                held = self.q_cmd.copy()
                self.v_cmd = np.zeros_like(held)
                return ClampResult(held, np.abs(held - q_target) > 1e-12, True, tuple(reasons))
        q, clipped = clamp_to_box(q_target, self._next_box())
        if np.count_nonzero(clipped):
            reasons.append(f"clipped joints {np.flatnonzero(clipped).tolist()} to the tick box")
        self.v_cmd = (q - self.q_cmd) / self.dt
        self.q_cmd = q
        return ClampResult(q.copy(), clipped, False, tuple(reasons))

    def hold(self) -> np.ndarray:
        """The last command, with velocity set to zero (used by safe stops)."""
        self.v_cmd = np.zeros_like(self.q_cmd)
        return self.q_cmd.copy()

    def _check(self, q: np.ndarray, what: str) -> None:
        n = len(self.limits.q_min)
        if q.shape != (n,):
            raise SafetyError(f"{what} must have shape ({n},), got {q.shape}")
        if not np.isfinite(q).all():
            raise SafetyError(f"{what} is not finite: {q.tolist()}")
