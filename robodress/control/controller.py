"""The controller: runs an action queue at the rig's control rate over any backend.

Each tick: read the state, step the current action, pass its target (or, to hold,
one tick of a stop ramp) through the backend's safety filter, log the tick, wait
for the next tick. Overruns (a tick longer than the control period in real-time
mode) are logged; repeated overruns slow the task down (the speed scale ramps to
half), then stop it safely.

Every stop is a ramp inside the acceleration limits: an action that ends, a failure,
the operator's stop and the end at ``max_seconds`` brake the command to rest (the
actions keep their commands brakeable: alignment checks each answer's stop ramp),
logged tick by tick with ``stop`` naming why, before the backend's safe stop. Only a
hardware fault (the servos' own stop) or a diverged simulation skips the ramp.

A joint whose measured position trails its last command by more than the stall bound
is blocked (the arm pushes against the other arm, the body or a taut garment): the run
stops with the failure ``blocked`` and the command ramps back onto where the rig *is*
(braking ahead, :meth:`~robodress.hal.base.Backend.hold_at`), so no servo goes on
pushing. Without that stop a position servo presses at full torque while
the command runs ahead, and when the obstacle gives way it snaps back faster than its
speed limit (measured in the twin: two hands pressed together at 62 N, the elbow 1.1 rad
behind its command, then 13 % over its speed limit once free).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from robodress.actions.base import ActionContext, ActionPrimitive, Status
from robodress.control.ticklog import TickLog
from robodress.errors import HardwareError, RobodressError, SafetyError, SimulationError
from robodress.failures import Failure, failure_of
from robodress.hal.base import Backend, CommandReport
from robodress.safety import lagging_joints

log = logging.getLogger(__name__)


@dataclass
class ActionOutcome:
    """How one action ended."""

    label: str
    kind: str
    status: str
    t_start: float
    t_end: float
    failure: Failure | None = None
    reason: str = ""


@dataclass
class RunResult:
    """How the queue ended."""

    completed: bool
    outcomes: list[ActionOutcome] = field(default_factory=list)
    failure: Failure | None = None
    reason: str = ""
    ticks: int = 0
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    overruns: int = 0
    clips: int = 0


TickHook = Callable[[int, dict], None]

#: Default stall bound [rad]: a joint this far behind its command is blocked. The twin's
#: position servos trail by at most 0.28 rad at full speed under gravity (largest over
#: whole sleeve runs), a blocked one by more than 1 rad.
STALL_LAG = 0.4

#: Longest stop ramp [s]: a ramp that has not come to rest by then ends in the safe stop.
MAX_RAMP_SECONDS = 10.0


class Controller:
    """Runs actions one after another, one step per control tick.

    Args:
        ctx: The action context (backend connected).
        log: Where ticks are logged.
        realtime: True on hardware or a real-time twin: overruns are counted and acted on.
        max_overruns: Consecutive overruns before the task is slowed; twice that stops it.
        on_tick: Optional hook called after each tick (progress bars, shadows, recorders).
        stall_lag: A joint trailing its last command by more than this is blocked and
            stops the run [rad]; None switches the check off.
    """

    def __init__(
        self,
        ctx: ActionContext,
        ticklog: TickLog,
        realtime: bool = False,
        max_overruns: int = 5,
        on_tick: TickHook | None = None,
        stall_lag: float | None = STALL_LAG,
    ) -> None:
        if stall_lag is not None and not stall_lag > 0:
            raise ValueError(f"stall_lag must be > 0 or None, got {stall_lag}")
        self.ctx = ctx
        self.stall_lag = stall_lag
        self.ticklog = ticklog
        self.realtime = realtime
        self.max_overruns = max_overruns
        self.on_tick = on_tick
        self._ramp_tick = 0

    def run(self, actions: list[ActionPrimitive], max_seconds: float | None = None) -> RunResult:
        """Run ``actions`` in order; stop at the first failure (and end in a safe stop)."""
        backend = self.ctx.backend
        result = RunResult(completed=False)
        if not self.ticklog.has_limits:
            full = backend.full_limits
            self.ticklog.set_limits(full.v_max, full.a_max, backend.control_dt,
                                    self.ctx.rig.joint_names)
        wall0 = time.perf_counter()
        t0 = backend.read_state().stamp
        tick = 0
        action: ActionPrimitive | None = None
        consecutive_overruns = 0
        slowed = False
        try:
            for action in actions:
                state = backend.read_state()
                outcome = ActionOutcome(
                    action.label, action.kind, "running", state.stamp, state.stamp
                )
                result.outcomes.append(outcome)
                action.start(self.ctx, state)
                log.info("action %s (%s) starts at t=%.2f", action.label, action.kind, state.stamp)
                while True:
                    tick_start = time.perf_counter()
                    state = backend.read_state()
                    self._check_stall(state.q, outcome)
                    step = action.step(self.ctx, state)
                    step_ms = (time.perf_counter() - tick_start) * 1e3
                    if step.stop or step.q_target is None:
                        report = backend.hold()  # one tick of the stop ramp
                    else:
                        report = backend.send_positions(step.q_target)
                    result.clips += int(report.clipped.any())
                    record = self._record(tick, state, action, report, step_ms)
                    record["info"] = step.info
                    backend.wait_for_tick()
                    tick_ms = (time.perf_counter() - tick_start) * 1e3
                    record["tick_ms"] = tick_ms
                    try:
                        if self.on_tick is not None:
                            self.on_tick(tick, record)  # may add to the record (camera frames)
                    finally:  # a stop raised by the hook: the tick was sent, so it is logged
                        self.ticklog.write(record)
                        tick += 1
                    if self.realtime and tick_ms > 1e3 * backend.control_dt * 1.05:
                        result.overruns += 1
                        consecutive_overruns += 1
                        log.warning("tick %d overran: %.1f ms", tick, tick_ms)
                        if consecutive_overruns == self.max_overruns and not slowed:
                            # Late ticks mean late corrections: halve every joint's speed
                            # (the filter ramps the new scale in).
                            backend.set_speed_scale(0.5 * backend.speed_scale)
                            slowed = True
                            log.warning("%d overruns in a row: speeds halved", self.max_overruns)
                        if consecutive_overruns >= 2 * self.max_overruns:
                            why = f"{consecutive_overruns} consecutive overruns"
                            raise _Stop(Failure.OVERRUN, why)
                    else:
                        consecutive_overruns = 0
                    if step.status is Status.DONE:
                        outcome.status = "done"
                        break
                    if step.status is Status.FAILED:
                        outcome.status = "failed"
                        outcome.failure, outcome.reason = step.failure, step.reason
                        raise _Stop(step.failure or Failure.ERROR, step.reason)
                    elapsed = state.stamp - t0
                    if max_seconds is not None and elapsed >= max_seconds:
                        outcome.status = "stopped"
                        result.reason = f"reached max_seconds={max_seconds:g}"
                        result.completed = True
                        tick = self._ramp(tick, action, "max_seconds", self._braking(action))
                        return self._finish(result, tick, t0, wall0)
                # The next action starts from rest (its plans are timed from rest).
                tick = self._ramp(tick, action, "action done", self._braking(action))
                outcome.t_end = backend.read_state().stamp
            result.completed = True
        except _Stop as stop:
            result.failure, result.reason = stop.failure, stop.reason
            log.warning("run stopped: %s (%s)", stop.failure, stop.reason)
            if stop.hold_measured is None:
                tick = self._stop_ramp(tick, action, stop.failure, self._braking(action))
            else:  # stop pushing: the command goes back onto where the rig is
                q_hold = stop.hold_measured.copy()
                tick = self._stop_ramp(
                    tick, action, stop.failure, lambda: backend.hold_at(q_hold), q_hold
                )
            backend.safe_stop()
        except RobodressError as exc:
            result.failure, result.reason = failure_of(exc), str(exc)
            if result.outcomes:
                result.outcomes[-1].status = "failed"
                result.outcomes[-1].failure = result.failure
                result.outcomes[-1].reason = str(exc)
            log.warning("run stopped by %s: %s", type(exc).__name__, exc)
            log.debug("where it was raised", exc_info=True)
            if isinstance(exc, HardwareError):
                self.ticklog.mark_fault()  # the servos' own stop: not a commanded ramp
            if not isinstance(exc, (HardwareError, SimulationError)):
                tick = self._stop_ramp(tick, action, result.failure, self._braking(action))
            backend.safe_stop()
        return self._finish(result, tick, t0, wall0)

    def _record(
        self, tick: int, state, action: ActionPrimitive, report: CommandReport, step_ms: float
    ) -> dict:
        backend = self.ctx.backend
        return {
            "tick": tick,
            "t": state.stamp,
            "action": action.label,
            "kind": action.kind,
            "q": state.q,
            "qd": state.qd,
            "q_cmd": report.q_commanded,
            "scale": backend.speed_scale_now,
            "clipped": np.flatnonzero(report.clipped).tolist(),
            "held": report.held,
            "give_ways": backend.give_ways,
            "step_ms": step_ms,
        }

    def _braking(self, action: ActionPrimitive | None) -> Callable[[], CommandReport]:
        """One tick of a stop: the action's own ramp (along its path), else the backend's."""
        backend = self.ctx.backend

        def send() -> CommandReport:
            q = action.stop_target(self.ctx) if action is not None else None
            return backend.hold() if q is None else backend.send_positions(q)

        return send

    def _ramp(
        self,
        tick: int,
        action: ActionPrimitive,
        why: str,
        send: Callable[[], CommandReport],
        goal: np.ndarray | None = None,
    ) -> int:
        """Send ``send()`` every tick until the command rests (on ``goal`` if given).

        Returns the next tick number. The ticks are logged like the action's (``stop``
        says why). A stop asked for again while the ramp runs (the operator's key still
        pressed) changes nothing.
        """
        backend: Backend = self.ctx.backend

        def resting() -> bool:
            if not backend.at_rest:
                return False
            return goal is None or float(np.max(np.abs(backend.last_command() - goal))) < 1e-9

        for _ in range(int(MAX_RAMP_SECONDS / backend.control_dt)):
            self._ramp_tick = tick  # where a fault during the ramp leaves the count
            if resting():
                return tick
            tick_start = time.perf_counter()
            state = backend.read_state()
            report = send()
            record = self._record(tick, state, action, report, 0.0)
            record.update(stop=why, info={})
            backend.wait_for_tick()
            record["tick_ms"] = (time.perf_counter() - tick_start) * 1e3
            if self.on_tick is not None:
                try:
                    self.on_tick(tick, record)
                except SafetyError as exc:  # a stop asked for again: already stopping
                    log.debug("during the stop ramp: %s", exc)
            self.ticklog.write(record)
            tick += 1
        log.warning("the stop ramp (%s) did not come to rest in %g s", why, MAX_RAMP_SECONDS)
        return tick

    def _stop_ramp(
        self,
        tick: int,
        action: ActionPrimitive | None,
        why: str | None,
        send: Callable[[], CommandReport],
        goal: np.ndarray | None = None,
    ) -> int:
        """:meth:`_ramp` on the way to the safe stop: a fault during it ends the ramp."""
        if action is None:
            return tick
        try:
            return self._ramp(tick, action, why or "stop", send, goal)
        except RobodressError as exc:
            log.warning("stop ramp ended by %s: %s", type(exc).__name__, exc)
            if isinstance(exc, HardwareError):
                self.ticklog.mark_fault()
            return self._ramp_tick

    def _check_stall(self, q: np.ndarray, outcome: ActionOutcome) -> None:
        """Stop the run when an arm joint trails its last command by more than the bound.

        Gripper joints are left out: a gripper closing on cloth stops short by design.
        """
        if self.stall_lag is None:
            return
        q_cmd = self.ctx.backend.last_command()
        arm = self.ctx.rig.arm_joint_indices
        blocked = arm[lagging_joints(q[arm], q_cmd[arm], self.stall_lag)]
        if not blocked.size:
            return
        names = self.ctx.rig.joint_names
        worst = int(blocked[np.argmax(np.abs(q - q_cmd)[blocked])])
        reason = (
            f"{names[worst]} trails its command by {abs(q[worst] - q_cmd[worst]):.2f} rad "
            f"(stall bound {self.stall_lag:g} rad; blocked: "
            f"{', '.join(names[i] for i in blocked)}): the arm is blocked, held where it is"
        )
        outcome.status, outcome.failure, outcome.reason = "failed", Failure.BLOCKED, reason
        raise _Stop(Failure.BLOCKED, reason, hold_measured=q)

    def _finish(self, result: RunResult, tick: int, t0: float, wall0: float) -> RunResult:
        result.ticks = tick
        result.sim_seconds = self.ctx.backend.read_state().stamp - t0
        result.wall_seconds = time.perf_counter() - wall0
        if result.outcomes and result.outcomes[-1].status == "running":
            result.outcomes[-1].t_end = self.ctx.backend.read_state().stamp
        return result


class _Stop(Exception):
    def __init__(
        self, failure: Failure, reason: str, hold_measured: np.ndarray | None = None
    ) -> None:
        super().__init__(reason)
        self.failure = failure
        self.reason = reason
        self.hold_measured = hold_measured
