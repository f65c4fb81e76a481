"""The one definition of a safe joint command (pure: no I/O, no clock).

Every path that commands a joint goes through here: the IK uses
:func:`command_box` as its bounds, every HAL backend passes its targets through
:class:`CommandFilter` (nothing outside the HAL touches the filter). A command is
safe when it lies in the per-tick box: the joint limits, intersected with the speed
window around the last command (``q_cmd +- v_max * dt``), the acceleration window
around the last command's velocity, and a braking bound (the joint can still stop
at its limit). Priority when the rules conflict: joint limits, then speed, then
acceleration; such a conflict (a *give-way*) is counted, never silent.

A joint whose last command lies outside its range (a rig resting just outside it)
may only move toward the range, inside the speed and acceleration windows.

Stops are ramps: :func:`brake_velocity` slows the joints together, inside their
acceleration limits, until they rest, and :func:`seek_velocity` moves toward a far
target braking ahead of it, so it stops on the target instead of overshooting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robodress.errors import SafetyError

_PIECE_OFFSETS = np.array([-1.0, 0.0, 1.0])
#: The filter works to this fraction of each acceleration limit, so that a command's
#: second difference, recomputed from the positions, stays within the limit after the
#: floating-point rounding of the subtraction (relative 1e-13 at most on these scales).
_ACCEL_SHARE = 1.0 - 1e-9
_ROUNDING = 0.5e-9  # a conflict this small (relative to a_max * dt) is floating-point rounding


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
    #: Joints whose acceleration window gave way to a harder rule, shape like ``lower``.
    gave_way: np.ndarray | None = None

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
        The box; it is never empty and always lies inside the joint limits (or, for a
        joint outside them, between its last command and its range) and the speed
        window around ``q_cmd``. Where the acceleration window conflicts with those,
        it gives way and ``gave_way`` marks the joint.
    """
    if dt <= 0:
        raise SafetyError(f"control period must be > 0, got {dt}")
    a_max = limits.a_max * _ACCEL_SHARE
    q_cmd = np.asarray(q_cmd)
    # A joint outside its range may stay where it is: its range reaches to its command.
    q_min, q_max = np.minimum(limits.q_min, q_cmd), np.maximum(limits.q_max, q_cmd)
    to_max = limits.q_max - q_cmd
    # Velocities allowed by the limits, the speed window and the braking distance.
    v_lo = np.maximum((q_min - q_cmd) / dt, -limits.v_max)
    v_hi = np.minimum(to_max / dt, limits.v_max)
    # Both braking bounds in one call: distance to the upper limit, then to the lower one.
    brake = braking_speed(np.maximum(np.array((to_max, q_cmd - limits.q_min)), 0.0), a_max, dt)
    v_lo = np.minimum(np.maximum(v_lo, -brake[1]), 0.0)
    v_hi = np.maximum(np.minimum(v_hi, brake[0]), 0.0)
    gave_way = None
    if use_acceleration:
        a_lo = v_cmd - a_max * dt
        a_hi = v_cmd + a_max * dt
        lo = np.maximum(v_lo, a_lo)
        hi = np.minimum(v_hi, a_hi)
        empty = lo > hi
        if np.count_nonzero(empty):  # a third of any()'s cost on small arrays
            # Acceleration gives way: take the end of the limit/speed interval nearest to it.
            lo = np.where(empty, np.where(a_hi < v_lo, v_lo, v_hi), lo)
            hi = np.where(empty, lo, hi)
            # A conflict within half the acceleration share is rounding of the exact braking
            # bound (the window is met against the full limit): not a give-way.
            gave_way = (lo - a_hi > _ROUNDING * dt * limits.a_max) | (
                a_lo - hi > _ROUNDING * dt * limits.a_max
            )
        v_lo, v_hi = lo, hi
    # ndarray.clip is np.clip without its dispatch layer (same ufunc, same result).
    lower = (q_cmd + v_lo * dt).clip(q_min, q_max)
    upper = (q_cmd + v_hi * dt).clip(q_min, q_max)
    return CommandBox(lower, np.maximum(upper, lower), gave_way)


def brake_velocity(v_cmd: np.ndarray, a_max: np.ndarray, dt: float) -> np.ndarray:
    """The next velocity of a stop ramp [rad/s]: all joints slow together, in proportion.

    The velocity keeps its direction (the ramp runs on along the straight line the last
    step took, where the action certified it) and shrinks by the most the tightest
    joint's acceleration limit allows in one tick, to zero at the end.
    """
    speed = np.abs(v_cmd)
    moving = speed > 1e-12
    if not np.count_nonzero(moving):
        return np.zeros_like(v_cmd)
    shrink = float(np.min(_ACCEL_SHARE * a_max[moving] * dt / speed[moving]))
    return np.where(moving, v_cmd * max(0.0, 1.0 - shrink), 0.0)


def brake_path(
    q_cmd: np.ndarray, v_cmd: np.ndarray, limits: JointLimits, dt: float
) -> np.ndarray:
    """Every command of the stop ramp from ``q_cmd`` moving at ``v_cmd``, shape (m, n).

    Row 0 is the first braking command, the last row the pose where the ramp rests
    (empty when already at rest). The IK checks this path so a stop stays collision-free.
    """
    q, v = np.asarray(q_cmd, dtype=float), np.asarray(v_cmd, dtype=float)
    out = []
    while np.count_nonzero(v):
        v = brake_velocity(v, limits.a_max, dt)
        q = q + v * dt
        out.append(q)
    return np.array(out).reshape(-1, len(q))


def seek_velocity(
    q_cmd: np.ndarray, q_target: np.ndarray, limits: JointLimits, dt: float
) -> np.ndarray:
    """Velocity toward ``q_target`` that can still stop on it [rad/s] (braking ahead).

    Each joint goes as fast as its speed limit and its braking distance to the target
    allow; clipped into the acceleration window, the command then decelerates onto the
    target instead of overshooting it (:func:`braking_speed` is exact in discrete time).
    """
    err = np.asarray(q_target, dtype=float) - q_cmd
    a_max = limits.a_max * _ACCEL_SHARE
    speed = np.minimum(limits.v_max, braking_speed(np.abs(err), a_max, dt))
    return np.sign(err) * np.minimum(speed, np.abs(err) / dt)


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


def scale_step(limits: JointLimits, dt: float, scale_to: float) -> float:
    """Largest drop of the speed scale in one tick on the way down to ``scale_to``.

    The speed window then shrinks by at most half of one tick's acceleration window
    (at the smallest scale of the ramp), so a joint at full speed can follow it.
    """
    return 0.5 * float(np.min(limits.a_max / limits.v_max)) * dt * scale_to**2


class CommandFilter:
    """Stateful filter that makes every outgoing command safe.

    It remembers the last command and its velocity so each call clamps into the
    current :func:`command_box`; the lag guard brakes (instead of pushing on) while the
    measured position trails the command by more than ``lag_bound`` (a stalled or
    overloaded joint is not pushed further). One speed scale governs its limits: a
    change ramps in (:func:`scale_step`), never in one tick, and waits while a joint
    braking toward its limit could not keep the lower limits.

    Args:
        limits: Joint limits at full speed.
        dt: Control period [s].
        lag_bound: Largest tolerated |measured - commanded| per joint [rad], or None.
        speed_scale: Fraction of the speed limits to allow, in (0, 1] (acceleration
            limits scale with its square).

    Attributes:
        full_limits: The limits at full speed.
        limits: The limits in force this tick (scaled).
        speed_scale: The scale in force this tick.
        target_scale: The scale being ramped toward.
        give_ways: Joint-ticks where the acceleration window gave way to a harder rule.
    """

    def __init__(
        self,
        limits: JointLimits,
        dt: float,
        lag_bound: np.ndarray | None = None,
        speed_scale: float = 1.0,
    ) -> None:
        self.full_limits = limits
        self.dt = dt
        self.lag_bound = lag_bound
        self.limits = limits.scaled(speed_scale)
        self.speed_scale = self.target_scale = float(speed_scale)
        self.q_cmd: np.ndarray = None  # type: ignore[assignment]
        self.v_cmd: np.ndarray = None  # type: ignore[assignment]
        self.give_ways = 0
        self._prepared: tuple | None = None
        self._previous: tuple[np.ndarray, np.ndarray] | None = None
        self._ramped_for: np.ndarray | None = None

    def reset(self, q: np.ndarray) -> None:
        """Start from a measured pose (at connect), at rest.

        The pose is kept as it is, even outside the joint range: the next commands
        may only move such a joint toward its range.
        """
        q = np.asarray(q, dtype=float)
        self._check(q, "reset pose")
        self.q_cmd = q.copy()
        self.v_cmd = np.zeros_like(self.q_cmd)
        self._previous = None

    def set_speed_scale(self, speed_scale: float) -> None:
        """Ramp the speed scale toward ``speed_scale`` in (0, 1] over the next ticks."""
        self.full_limits.scaled(speed_scale)  # validates
        self.target_scale = float(speed_scale)

    @property
    def at_rest(self) -> bool:
        """The last command's velocity is zero (below 1e-9 rad/s), or there is no command yet."""
        return self.v_cmd is None or float(np.max(np.abs(self.v_cmd), initial=0.0)) <= 1e-9

    def box(self) -> CommandBox:
        """The box the next command must lie in (the IK's bounds; a scale ramp steps first)."""
        if self.q_cmd is None:
            raise SafetyError("the command filter has no start pose: call reset() first")
        self._ramp_scale()
        return command_box(self.limits, self.q_cmd, self.v_cmd, self.dt)

    def prepare(self) -> None:
        """Compute the next command's box ahead of :meth:`apply` (a speed-up only).

        A backend calls it while a bus transaction is in flight. :meth:`apply` uses that
        box only if none of what it depends on (``limits``, ``dt``, ``q_cmd``,
        ``v_cmd``) has been reassigned since, so the result is the same either way (the
        arrays are never changed in place: every update assigns new ones).
        """
        if self.q_cmd is not None:
            box = self.box()
            self._prepared = (self.limits, self.dt, self.q_cmd, self.v_cmd, box)

    def _ramp_scale(self) -> None:
        """One tick of the speed scale's ramp toward its target (once per command)."""
        s, goal = self.speed_scale, self.target_scale
        if s == goal or self._ramped_for is self.q_cmd:
            return
        self._ramped_for = self.q_cmd
        if goal > s:
            s = goal  # faster limits never force a command to change
        else:
            s = max(goal, s - scale_step(self.full_limits, self.dt, goal))
            limits = self.full_limits.scaled(s)
            box = command_box(limits, self.q_cmd, self.v_cmd, self.dt)
            if box.gave_way is not None and np.count_nonzero(box.gave_way):
                return  # a joint braking near its limit needs the old limits a tick longer
        self.speed_scale = s
        self.limits = self.full_limits.scaled(s)

    def _next_box(self) -> CommandBox:
        self._ramp_scale()
        p = self._prepared
        if (p is not None and p[0] is self.limits and p[1] == self.dt and p[2] is self.q_cmd
                and p[3] is self.v_cmd):
            return p[4]
        return self.box()

    def apply(
        self, q_target: np.ndarray, q_measured: np.ndarray | None = None, seek: bool = False
    ) -> ClampResult:
        """Make ``q_target`` safe, remember it as the last command and return it.

        Args:
            q_target: The target [rad], shape (n,).
            q_measured: The measured pose, for the lag guard (None: no guard).
            seek: Treat ``q_target`` as a goal to reach and rest on, however far: the
                command brakes ahead of it (:func:`seek_velocity`) instead of running
                into it at speed and overshooting.

        Raises:
            SafetyError: ``q_target`` has the wrong shape or is not finite (nothing is commanded).
        """
        q_target = np.asarray(q_target, dtype=float)
        self._check(q_target, "target")
        if q_measured is not None and self.lag_bound is not None:
            lag = lagging_joints(np.asarray(q_measured, dtype=float), self.q_cmd, self.lag_bound)
            if np.count_nonzero(lag):
                trailing = np.flatnonzero(lag).tolist()
                q = self._brake_command()
                reason = f"lag guard: joints {trailing} trail the command (braking)"
                return ClampResult(q, np.abs(q - q_target) > 1e-12, True, (reason,))
        box = self._next_box()
        wanted = q_target
        if seek:
            v = seek_velocity(self.q_cmd, q_target, self._seek_limits(), self.dt)
            wanted = self.q_cmd + v * self.dt
        q, clipped = clamp_to_box(wanted, box)
        clipped = np.abs(q - q_target) > 1e-12 if seek else clipped
        reasons = self._count(box)
        if not seek and np.count_nonzero(clipped):
            reasons.append(f"clipped joints {np.flatnonzero(clipped).tolist()} to the tick box")
        self._advance(q)
        return ClampResult(q.copy(), clipped, False, tuple(reasons))

    def _seek_limits(self) -> JointLimits:
        """Brake ahead with the lowest acceleration a running scale ramp will reach."""
        if self.target_scale >= self.speed_scale:
            return self.limits
        low = self.full_limits.scaled(self.target_scale)
        return JointLimits(self.limits.q_min, self.limits.q_max, self.limits.v_max, low.a_max)

    def hold(self) -> np.ndarray:
        """One tick of the stop ramp: every joint slows within its acceleration limit.

        At rest it holds the last command. Returns the command (also remembered).
        """
        return self._brake_command().copy()

    def stop(self) -> np.ndarray:
        """The last command, velocity set to zero in place (the hardware's own safe stop)."""
        self.v_cmd = np.zeros_like(self.q_cmd)
        return self.q_cmd.copy()

    def undo(self) -> None:
        """Forget the last command (the backend could not write it): back to the one before."""
        if self._previous is not None:
            self.q_cmd, self.v_cmd = self._previous
            self._previous = None

    def _brake_command(self) -> np.ndarray:
        box = self._next_box()
        v = brake_velocity(self.v_cmd, self.limits.a_max, self.dt)
        q, _ = clamp_to_box(self.q_cmd + v * self.dt, box)
        self._count(box)
        self._advance(q)
        return q

    def _count(self, box: CommandBox) -> list[str]:
        if box.gave_way is None or not np.count_nonzero(box.gave_way):
            return []
        joints = np.flatnonzero(box.gave_way).tolist()
        self.give_ways += len(joints)
        return [f"acceleration gave way on joints {joints} (a joint limit or speed rule)"]

    def _advance(self, q: np.ndarray) -> None:
        self._previous = (self.q_cmd, self.v_cmd)
        self.v_cmd = (q - self.q_cmd) / self.dt
        self.q_cmd = q

    def _check(self, q: np.ndarray, what: str) -> None:
        n = len(self.full_limits.q_min)
        if q.shape != (n,):
            raise SafetyError(f"{what} must have shape ({n},), got {q.shape}")
        if not np.isfinite(q).all():
            raise SafetyError(f"{what} is not finite: {q.tolist()}")
