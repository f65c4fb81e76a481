"""Hardware-in-the-loop sessions (``robodress run --hw X --task T``): a task on the servos.

:func:`run_session` validates the config and the task, reads the servos once with
torque off (models, hardware errors, the pose inside its limits), prints the plan
and asks before anything moves. Then it connects the Dynamixel backend and runs the
lead's :class:`~robodress.control.controller.Controller` on it: first a planned move
to the task's start pose, then the task's actions.

:class:`HilBackend` is the Dynamixel backend with three additions:

- a kinematic shadow (:class:`ShadowCheck`) checks every pose before it is written
  against the rig's own collision spheres and the body's obstacle spheres, and
  refuses it with a :class:`~robodress.errors.SafetyError` (the filter goes back to
  the last pose written, so the safe stop holds a pose that was checked);
- a keep-alive thread: while the controller computes (an action planning its path,
  the twin stepping) it rewrites the last goal each period, so the servos' Bus
  Watchdog does not trip;
- a lock around every bus access, shared by the controller's thread and the keep-alive.

Enter or space (at a terminal) and Ctrl-C stop the session at the next tick, in the
backend's safe stop; a second Ctrl-C interrupts at once (the backend's exit still
stops the rig). ``cloth_source: camera`` is refused (no perception layer yet).

When an action needs a cloth observation (approach, align, a drag with ``offset_from``;
any action type other than track, idle, grip, release, stretch and drag) and the
task says ``cloth_source: sim``, the twin runs in lockstep after the move to the start
pose (:meth:`HilBackend.attach_twin`): the task's scene is built at the start pose, the
twin gets every command written to the servos and steps one control period per tick,
and its cloth is the observation. The session then runs at the twin's pace: ticks
take as long as the twin needs (slower than real time), each still moves at most one
period's worth of the speed limits, so no servo exceeds them, and state stamps follow
the twin's clock so action timeouts mean what they mean in the twin. The controller
runs this phase without overrun checks; the keep-alive feeds the servos while the twin
steps. The twin's verdict (dressed or not, the ratios) goes into the summary.

The session is recorded in a run folder: ``ticks.jsonl`` (the controller's tick log,
its ticks numbered across both phases), ``bus.jsonl`` (per-tick servo telemetry and
bus events), ``session.log`` and ``summary.json``.
"""

from __future__ import annotations

import json
import logging
import os
import select
import signal
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import mujoco
import numpy as np

from robodress.actions.base import ActionContext, ActionPrimitive
from robodress.actions.solvers import SolverCache
from robodress.actions.track import Track
from robodress.control import runfolder, tasks
from robodress.control.controller import Controller, RunResult
from robodress.control.session import (
    TrialObserver,
    TrialVariation,
    build_actions,
    check_task,
    final_metrics,
    pose_vector,
    scene_params,
    world_from_scene,
)
from robodress.control.ticklog import TickLog
from robodress.control.world import World, capsule_spheres
from robodress.errors import ConfigError, HardwareError, RobodressError, SafetyError
from robodress.hal.base import Backend, ClothObservation, CommandReport, JointState
from robodress.hal.dynamixel.backend import DynamixelBackend
from robodress.hal.dynamixel.bus import DynamixelBus
from robodress.hal.dynamixel.config import HardwareConfig, load_hw_config
from robodress.hal.dynamixel.registers import Register, decode_hardware_error
from robodress.model import MujocoKinematics, RigModel, load_rig
from robodress.planning import ObstacleSpheres

log = logging.getLogger(__name__)

#: Speed scale of the first session on a rig (per hw_config and calibration).
FIRST_SESSION_SPEED = 0.5
#: Sphere overlap the shadow tolerates [m] (planned paths may touch: spheres are padded).
SHADOW_TOLERANCE = 0.002
EXIT_OK, EXIT_FAULT, EXIT_USAGE, EXIT_OPERATOR, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class OperatorStop(SafetyError):
    """The person at the rig stopped the session (Enter, space or Ctrl-C)."""


class ShadowCheck:
    """Clearance of commanded poses against the rig's spheres and static obstacles.

    Args:
        rig: The rig.
        kin: Its numeric kinematics.
        obstacles: Static obstacle spheres (the body being dressed) [m].
        tolerance: Sphere overlap allowed [m].
    """

    def __init__(self, rig: RigModel, kin: MujocoKinematics, obstacles: ObstacleSpheres,
                 tolerance: float = SHADOW_TOLERANCE) -> None:
        self.rig, self.kin, self.obstacles, self.tolerance = rig, kin, obstacles, tolerance
        self.refusals = 0
        self.checks = 0

    def clearance(self, q: np.ndarray) -> tuple[float, str]:
        """Smallest sphere gap at ``q`` [m] (< 0: overlap) and the two parts that have it."""
        c = self.kin.sphere_centers(q)
        s = self.rig.spheres
        pairs = s.pairs
        gaps = (np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
                - s.radii[pairs[:, 0]] - s.radii[pairs[:, 1]])
        k = int(np.argmin(gaps)) if len(gaps) else -1
        best = float(gaps[k]) if k >= 0 else np.inf
        what = f"{self._body(pairs[k, 0])} and {self._body(pairs[k, 1])}" if k >= 0 else ""
        if len(self.obstacles.radii):
            d = (np.linalg.norm(c[:, None] - self.obstacles.centers[None], axis=2)
                 - s.radii[:, None] - self.obstacles.radii[None])
            i, _ = np.unravel_index(int(np.argmin(d)), d.shape)
            if d.min() < best:
                best, what = float(d.min()), f"{self._body(i)} and the body"
        return best, what

    def _body(self, sphere: int) -> str:
        bid = int(self.rig.spheres.body_ids[sphere])
        return mujoco.mj_id2name(self.rig.mj_model, mujoco.mjtObj.mjOBJ_BODY, bid) or str(bid)

    def check(self, q: np.ndarray, what: str = "commanded pose") -> None:
        """Raise :class:`SafetyError` when ``q`` overlaps more than the tolerance."""
        self.checks += 1
        gap, parts = self.clearance(q)
        if gap < -self.tolerance:
            self.refusals += 1
            raise SafetyError(f"shadow: the {what} puts {parts} {-1e3 * gap:.1f} mm into each "
                              "other; not sent")


class HilBackend(DynamixelBackend):
    """:class:`DynamixelBackend` with the shadow check, a keep-alive and a bus lock.

    Args:
        rig: The rig.
        config: The validated hardware config.
        shadow: The pose check run before every write.
        keepalive: Start the keep-alive thread at connect.
        **kwargs: Passed to :class:`DynamixelBackend` (``bus``, ``speed_scale``, ...).
    """

    def __init__(self, rig: RigModel, config: HardwareConfig, shadow: ShadowCheck,
                 keepalive: bool = True, **kwargs: Any) -> None:
        super().__init__(rig, config, **kwargs)
        self.shadow = shadow
        self.keepalive = keepalive
        self.keepalive_cycles = 0
        self.keepalive_error: RobodressError | None = None
        self._lock = threading.RLock()
        self._last_bus = 0.0
        self._sent: np.ndarray | None = None
        self._quit = threading.Event()
        self._thread: threading.Thread | None = None
        self.twin: Backend | None = None
        self._t_attach = self._twin0 = 0.0

    # --- the twin in lockstep --------------------------------------------------------------
    def attach_twin(self, twin: Backend) -> None:
        """Follow the session with ``twin`` (connected) from now on.

        The twin gets every command written, steps one control period per tick and
        supplies the cloth; state stamps then run at its pace.
        """
        with self._lock:
            self._t_attach = super().read_state().stamp
            self._twin0 = twin.read_state().stamp
            self.twin = twin

    def _stamp(self, hw_stamp: float) -> float:
        if self.twin is None:
            return hw_stamp
        return self._t_attach + self.twin.read_state().stamp - self._twin0

    def _cloth_observation(self) -> ClothObservation | None:
        return self.twin.cloth_observation() if self.twin is not None else None

    # --- the shadow ------------------------------------------------------------------------
    def _write_positions(self, q: np.ndarray) -> None:
        try:
            self.shadow.check(q)
        except SafetyError:
            if self._sent is not None:
                self.filter.reset(self._sent)  # the safe stop holds the last pose written
            raise
        super()._write_positions(q)
        self._sent = q.copy()
        if self.twin is not None:
            self.twin.send_positions(q)

    # --- one thread at a time on the bus ---------------------------------------------------
    def _locked(self, fn: Callable[..., Any], *args: Any) -> Any:
        with self._lock:
            try:
                return fn(*args)
            finally:
                self._last_bus = time.monotonic()

    def connect(self) -> None:
        self._locked(super().connect)
        self._sent = self.filter.q_cmd.copy()
        if self.keepalive and self._thread is None:
            self._quit.clear()
            self._thread = threading.Thread(target=self._keep_alive, daemon=True,
                                            name="hil-keepalive")
            self._thread.start()

    def close(self) -> None:
        self._quit.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._locked(super().close)

    def read_state(self) -> JointState:
        s = self._locked(super().read_state)
        return s if self.twin is None else JointState(s.q, s.qd, self._stamp(s.stamp))

    def send_positions(self, q_target: np.ndarray) -> CommandReport:
        return self._locked(super().send_positions, q_target)

    def wait_for_tick(self) -> float:
        t = self._locked(super().wait_for_tick)
        if self.twin is None:
            return t
        self.twin.wait_for_tick()  # outside the lock: the keep-alive feeds the servos meanwhile
        return self._stamp(t)

    def grip(self, effector: str, feature: str) -> None:
        self._locked(super().grip, effector, feature)
        if self.twin is not None:
            self.twin.grip(effector, feature)

    def release(self, effector: str) -> None:
        self._locked(super().release, effector)
        if self.twin is not None:
            self.twin.release(effector)

    def safe_stop(self) -> None:
        self._locked(super().safe_stop)
        if self.twin is not None:
            self.twin.safe_stop()

    def _keep_alive(self) -> None:
        """While nobody else uses the bus for 1.5 periods: rewrite the last goal.

        The goal was checked and written already, so holding it is safe; the Sync Write
        needs no reply, so a busy Python thread (a path being planned) cannot make it
        fail the way a state read with its tight timeout would.
        """
        period = self.control_dt
        while not self._quit.wait(period):
            if time.monotonic() - self._last_bus < 1.5 * period:
                continue
            if not self._lock.acquire(timeout=period):
                continue
            try:
                if self.connected and self.stop_report is None and self._last_written is not None:
                    self._write_goal(self._last_written)
                    self.keepalive_cycles += 1
            except RobodressError as exc:  # the port is gone: the next cycle raises it
                self.keepalive_error = exc
                log.error("keep-alive: %s", exc)
            finally:
                self._last_bus = time.monotonic()
                self._lock.release()


class StopKeys:
    """Enter / space at a terminal and Ctrl-C set :attr:`event` (a second Ctrl-C interrupts).

    Args:
        event: The event to set (a new one when None).
        keys: Watch the terminal (only when stdin is one).
    """

    def __init__(self, event: threading.Event | None = None, keys: bool = True) -> None:
        self.event = event or threading.Event()
        self.reason = "stopped by the operator"
        self._keys = keys and sys.stdin.isatty()
        self._done = threading.Event()
        self._old_tty: list | None = None
        self._old_sigint: Any = None
        self._thread: threading.Thread | None = None

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self.event.is_set():
            raise KeyboardInterrupt
        self.reason = "stopped by Ctrl-C"
        self.event.set()

    def _watch(self) -> None:
        fd = sys.stdin.fileno()
        while not self._done.is_set():
            if select.select([fd], [], [], 0.1)[0]:
                if os.read(fd, 1) in (b"\n", b"\r", b" "):
                    self.reason = "stopped by the operator (stop key)"
                    self.event.set()

    def __enter__(self) -> StopKeys:
        if threading.current_thread() is threading.main_thread():
            self._old_sigint = signal.signal(signal.SIGINT, self._on_sigint)
        if self._keys:
            fd = sys.stdin.fileno()
            self._old_tty = termios.tcgetattr(fd)
            tty.setcbreak(fd)
            self._thread = threading.Thread(target=self._watch, daemon=True, name="stop-keys")
            self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._old_tty is not None:
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._old_tty)
        if self._old_sigint is not None:
            signal.signal(signal.SIGINT, self._old_sigint)


# --- what a session needs before it starts ---------------------------------------------------
#: Action types that never look at the cloth (a drag does only with ``offset_from``).
BLIND_ACTIONS = frozenset({"track", "idle", "grip", "release", "stretch", "drag"})


def cloth_needs(task: tasks.Task) -> list[tuple[int, str]]:
    """Actions that need a cloth observation: (index, type)."""
    return [(i, a.type) for i, a in enumerate(task.actions)
            if a.type not in BLIND_ACTIONS or getattr(a, "offset_from", None) is not None]


def session_world(task: tasks.Task, rig: RigModel) -> World:
    """The world the actions and the shadow use: the garment template and the body."""
    from robodress.cloth import make_sleeve  # noqa: PLC0415 - only sessions need the garment
    from robodress.hal.sim.mannequin import Mannequin  # noqa: PLC0415
    from robodress.hal.sim.scenes import layout  # noqa: PLC0415

    g = task.garment
    world = World(garment=make_sleeve(g.radius, g.length, n_vertices=g.n_vertices,
                                      interior_depth=g.interior_depth))
    if layout(task.scene).has_mannequin:
        m = Mannequin()
        world.body_points = {f"mannequin_{k}": np.asarray(v) for k, v in m.points().items()}
        world.body_capsules = [(c.p0, c.p1, c.radius) for c in m.capsules()]
        world.obstacles = ObstacleSpheres(*capsule_spheres(world.body_capsules))
    return world


def precheck(bus: DynamixelBus, config: HardwareConfig) -> np.ndarray:
    """The rig's pose [rad] read with torque untouched; raises naming servos that are not ready.

    Raises:
        HardwareError: A servo is silent, of another model or has a hardware error.
    """
    problems, ticks = [], []
    with bus:
        for j in config.joints:
            info = bus.ping(j.dxl_id)
            who = f"servo {j.dxl_id} ({j.joint})"
            if info is None:
                problems.append(f"{who} does not answer")
                continue
            if info.model_number != j.table.number:
                problems.append(f"{who} is a {info.model}, the config says {j.table.model}")
                continue
            bits = bus.read(j.dxl_id, j.table, Register.HARDWARE_ERROR_STATUS)
            if bits:
                problems.append(f"{who}: {', '.join(decode_hardware_error(bits))}")
            present = bus.read(j.dxl_id, j.table, Register.PRESENT_POSITION)
            homing = bus.read(j.dxl_id, j.table, Register.HOMING_OFFSET)
            ticks.append(present - homing + j.homing_offset)
    if problems:
        raise HardwareError(f"not ready on {bus.port.port_name}: {'; '.join(problems)} "
                            "(robodress-check tells more)")
    return config.tick_map().to_rad(np.array(ticks, dtype=np.int64))


def min_time(dq: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> float:
    """Shortest time of a straight joint move ``dq`` [rad] within ``v_max``, ``a_max`` [s]."""
    d = np.abs(dq)
    ramp = v_max**2 / a_max
    t = np.where(d > ramp, d / v_max + v_max / a_max, 2.0 * np.sqrt(d / a_max))
    return float(t.max()) if len(t) else 0.0


def plan_lines(task: tasks.Task, rig: RigModel, backend: DynamixelBackend, q_now: np.ndarray,
               q_start: np.ndarray) -> tuple[list[str], float, float]:
    """The plan in words, the expected time [s] and the extra time actions may take [s]."""
    lim = backend.limits
    t_move = min_time(q_start - q_now, lim.v_max, lim.a_max)
    lines = [f"  0 move to the start pose '{task.start_pose}'  >= {t_move:.1f} s"]
    expected, extra, q = t_move, 0.0, q_start
    for i, a in enumerate(task.actions):
        if a.type == "track":
            t = 0.0
            for p in a.poses:
                q_next = pose_vector(rig, q, task.poses[p])
                t += min_time(q_next - q, lim.v_max, lim.a_max)
                q = q_next
            expected += t
            text = f"track {', '.join(a.poses)}  >= {t:.1f} s"
        elif a.type == "idle":
            expected += a.seconds
            text = f"idle {a.seconds:g} s"
        elif a.type in ("grip", "release"):
            text = f"{a.type} {a.effector}" + (f" on {a.feature}" if a.type == "grip" else "")
        else:
            limit = getattr(a, "timeout", None) or getattr(a, "max_seconds", None)
            extra += limit or 0.0
            text = f"{a.type} {a.effector}" + (f"  <= {limit:g} s" if limit else "")
        lines.append(f"  {i + 1} {text}")
    return lines, expected, extra


def previous_sessions(root: Path, config: HardwareConfig) -> int:
    """Hardware sessions that ended without a fault on this config and calibration."""
    n = 0
    for summary in root.glob("*/summary.json"):
        try:
            s = json.loads(summary.read_text())
        except (OSError, ValueError):
            continue
        if (s.get("kind") == "hil" and s.get("hw_config") == str(config.path.resolve())
                and s.get("calibration_created") == config.calibration.created
                and s.get("exit_code") == EXIT_OK):
            n += 1
    return n


# --- the session -------------------------------------------------------------------------------
def _ask_terminal(question: str) -> bool:
    try:
        return input(f"{question} [y/N] ").strip().lower() in ("y", "yes")
    except EOFError:
        return False


class _TickRecorder:
    """Per tick: servo telemetry and new bus events to ``bus.jsonl``; the stop keys."""

    def __init__(self, backend: HilBackend, path: Path, keys: StopKeys) -> None:
        self.backend, self.keys = backend, keys
        self.fh: IO[str] = path.open("w")
        self._events = 0
        self.offset = 0

    def __call__(self, tick: int, record: dict[str, Any]) -> None:
        be = self.backend
        line: dict[str, Any] = {"tick": tick + self.offset, "t": record["t"],
                                "tick_ms": record.get("tick_ms")}
        tel = be.telemetry
        if tel is not None:
            line.update(temperature_max=float(tel.temperature.max()),
                        voltage_min=float(tel.voltage.min()),
                        hardware_error=[int(i) for i, b in zip(be.ids, tel.hardware_error) if b])
        new = be.events[self._events:]
        if new:
            line["events"] = [{"kind": e.kind, "ids": list(e.ids), "detail": e.detail}
                              for e in new]
            self._events = len(be.events)
        self.fh.write(json.dumps(line) + "\n")
        if self.keys.event.is_set():
            raise OperatorStop(self.keys.reason)

    def close(self) -> None:
        self.fh.close()


class _SessionLog:
    """``session.log`` in the run folder: the package's log at INFO while the session runs."""

    def __init__(self, run_dir: Path) -> None:
        self.handler = logging.FileHandler(run_dir / "session.log")
        self.handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: "
                                                    "%(message)s"))
        self.logger = logging.getLogger("robodress")
        self.level = self.logger.level
        self.logger.addHandler(self.handler)
        if self.logger.getEffectiveLevel() > logging.INFO:
            self.logger.setLevel(logging.INFO)

    def close(self) -> None:
        self.logger.removeHandler(self.handler)
        self.logger.setLevel(self.level)
        self.handler.close()


def run_session(
    hw_config: str | Path,
    task: str | Path,
    speed_scale: float | None = None,
    yes: bool = False,
    max_seconds: float | None = None,
    port_override: str | None = None,
    run_dir: Path | None = None,
    *,
    runs_root: Path | None = None,
    latency_ms: float | None = None,
    slack_ms: float = 1.0,
    stop_event: threading.Event | None = None,
    twin: bool = True,
    confirm: Callable[[str], bool] = _ask_terminal,
    seed: int = 0,
    out: IO[str] | None = None,
) -> int:
    """Run ``task`` on the servos of ``hw_config`` (see the module docstring); the exit code.

    Args:
        hw_config: The hardware config.
        task: A shipped task's name or a task file.
        speed_scale: Fraction of the speed limits; None: 0.5 for the first session on this
            config and calibration (found in the run folders), else 1.
        yes: Do not ask before moving.
        max_seconds: End the session (normally) after this long [s].
        port_override: Use this port instead of the config's.
        run_dir: The run folder (a new one under ``runs_root`` when None).
        runs_root: Where run folders are (``./runs`` by default).
        latency_ms: The adapter's latency [ms] (None: the FTDI latency timer).
        slack_ms: Added to every packet timeout [ms].
        stop_event: Set it to stop the session (the stop keys set it too).
        twin: Run the twin in lockstep when an action needs the cloth (else refuse them).
        confirm: Asks the question before anything moves.
        seed: Seed of the planners' random generator.
        out: Where the plan and the verdict are printed (stdout).

    Returns:
        0 completed without a fault (reaching ``max_seconds`` included), 1 a fault stopped it,
        3 the operator stopped it, 130 interrupted.

    Raises:
        ConfigError: The config or the task is invalid or cannot run on hardware (nothing moved).
        HardwareError: The servos are not ready (nothing moved).
    """
    out = out or sys.stdout
    task_path = tasks.resolve_task_path(task)
    t = tasks.load_task(task_path)
    if t.cloth_source == "camera":
        raise ConfigError(task_path, "cloth_source", "camera needs the perception layer, which "
                          "this version does not have yet: a hardware session cannot run it")
    needs = cloth_needs(t)
    if needs and not twin:
        i, kind = needs[0]
        raise ConfigError(task_path, f"actions[{i}]", f"{kind} needs a cloth observation: the "
                          "twin's cloth in lockstep, which this session was told not to run")
    rig = load_rig(t.rig)
    config = load_hw_config(hw_config, rig)
    q_start = pose_vector(rig, rig.home, t.poses[t.start_pose])
    scene = None
    if needs:
        from robodress.hal.sim import build_scene  # noqa: PLC0415 - MuJoCo scenes only here

        scene = build_scene(scene_params(t, TrialVariation(), q_start), rig=rig)
        world = world_from_scene(scene, rig)
    else:
        world = session_world(t, rig)
    check_task(t, task_path, rig, world)
    root = runs_root if runs_root is not None else (
        run_dir.parent if run_dir is not None else runfolder.DEFAULT_RUNS_DIR)
    first = previous_sessions(root, config) == 0
    scale = speed_scale if speed_scale is not None else (FIRST_SESSION_SPEED if first else 1.0)
    port = port_override or config.file.port
    bus = DynamixelBus(port, config.file.baud, latency_ms=latency_ms, slack_ms=slack_ms)
    q_now = precheck(bus, config)
    kin = MujocoKinematics(rig)
    shadow = ShadowCheck(rig, kin, world.obstacles)
    shadow.check(q_now, "measured pose")
    backend = HilBackend(rig, config, shadow, bus=bus, speed_scale=scale)
    solvers = SolverCache(rig, max_obstacles=len(world.obstacles.radii))
    actions: list[ActionPrimitive] = [Track("0:to_start", [q_start], rig.arm_joint_indices)]
    actions += build_actions(t, rig, solvers, q_start)
    lines, expected, extra = plan_lines(t, rig, backend, q_now, q_start)
    print(f"robodress run: {t.name} on {len(config.joints)} servos at {port} "
          f"({config.file.baud} baud), speed scale {scale:g}"
          + (" (first session on this calibration)" if first and speed_scale is None else ""),
          file=out)
    print("\n".join(lines), file=out)
    print(f"  expected >= {expected:.1f} s" + (f" (+ up to {extra:g} s)" if extra else "")
          + (f", at most {max_seconds:g} s" if max_seconds else ""), file=out)
    print("  speed limits [rad/s]: " + ", ".join(
        f"{n} {v:.2f}" for n, v in zip(rig.joint_names, backend.limits.v_max)), file=out)
    for g in t.grips:
        print(f"  the task starts with the garment's {g.feature} held by {g.effector}", file=out)
    if scene is not None:
        print("  cloth: the twin's, in lockstep (the session runs at the twin's pace, slower "
              "than real time)", file=out)
    print("  stop: Enter or space (at this terminal), or Ctrl-C", file=out)
    if not yes and not confirm("switch torque on and start?"):
        print("aborted: nothing moved", file=out)
        return EXIT_OPERATOR
    run_dir = run_dir or runfolder.new_run_dir(f"hil-{t.name}", root)
    run_dir.mkdir(parents=True, exist_ok=True)
    session_log = _SessionLog(run_dir)
    ticklog = _Ticks(run_dir / "ticks.jsonl")
    ticklog.write({"header": {"kind": "hil", "task": t.name, "task_file": str(task_path),
                              "rig": str(rig.path), "joints": rig.joint_names,
                              "dt": backend.control_dt, "seed": seed, "hw_config": str(hw_config),
                              "port": port, "speed_scale": scale,
                              "q_start": q_start.tolist()}})
    summary: dict[str, Any] = {
        "kind": "hil", "task": t.name, "task_file": str(task_path),
        "hw_config": str(config.path.resolve()), "calibration": str(config.calibration_path),
        "calibration_created": config.calibration.created, "port": port,
        "speed_scale": scale, "first_session": first, "max_seconds": max_seconds}
    code, result = EXIT_FAULT, None
    with StopKeys(stop_event) as keys:
        recorder = _TickRecorder(backend, run_dir / "bus.jsonl", keys)
        try:
            with backend:
                ctx = ActionContext(backend, rig, kin, world, np.random.default_rng(seed))
                if scene is None:
                    controller = Controller(ctx, ticklog, realtime=True, on_tick=recorder)
                    result = controller.run(actions, max_seconds)
                else:
                    result = _run_lockstep(ctx, scene, actions, ticklog, recorder, max_seconds,
                                           scale, t, summary)
            code = _exit_code(result, backend, keys)
        except KeyboardInterrupt:
            code = EXIT_INTERRUPTED
            summary["reason"] = "interrupted (Ctrl-C twice)"
        except RobodressError as exc:
            summary.update(failure=type(exc).__name__, reason=str(exc))
            log.error("session: %s", exc)
        finally:
            recorder.close()
            ticklog.close()
    report = backend.stop_report
    summary.update(_result_json(result) if result is not None else {"completed": False})
    summary.update(exit_code=code, stop_report=str(report) if report else None,
                   events=[{"t": e.time, "kind": e.kind, "ids": list(e.ids), "detail": e.detail}
                           for e in backend.events],
                   shadow={"checks": shadow.checks, "refusals": shadow.refusals},
                   keepalive_cycles=backend.keepalive_cycles,
                   files={"ticks": "ticks.jsonl", "bus": "bus.jsonl", "log": "session.log"})
    if code == EXIT_FAULT and summary.get("reason"):
        log.error("session stopped: %s", summary["reason"])
    session_log.close()
    runfolder.write_summary(run_dir, summary)
    word = {EXIT_OK: "done", EXIT_OPERATOR: "stopped by the operator",
            EXIT_INTERRUPTED: "interrupted"}.get(code, "STOPPED BY A FAULT")
    print(f"session {word}" + (f": {summary.get('reason')}" if summary.get("reason") else "")
          + f" -> {run_dir}", file=out)
    return code


class _Ticks(TickLog):
    """The tick log of a session run in phases: tick numbers continue across them."""

    offset = 0

    def write(self, record: dict[str, Any]) -> None:
        if "tick" in record:
            record = {**record, "tick": record["tick"] + self.offset}
        super().write(record)


def _merge(a: RunResult, b: RunResult) -> RunResult:
    return RunResult(b.completed, a.outcomes + b.outcomes, b.failure, b.reason, a.ticks + b.ticks,
                     a.sim_seconds + b.sim_seconds, a.wall_seconds + b.wall_seconds,
                     a.overruns + b.overruns, a.clips + b.clips)


def _run_lockstep(ctx: ActionContext, scene: Any, actions: list[ActionPrimitive], ticklog: _Ticks,
                  recorder: _TickRecorder, max_seconds: float | None, scale: float,
                  task: tasks.Task, summary: dict[str, Any]) -> RunResult:
    """The move to the start in real time, then the task with the twin in lockstep."""
    from robodress.hal.sim import SimBackend  # noqa: PLC0415

    backend: HilBackend = ctx.backend  # type: ignore[assignment]
    first = Controller(ctx, ticklog, realtime=True, on_tick=recorder).run(actions[:1], max_seconds)
    if not first.completed or first.failure is not None or first.reason:
        return first
    twin = SimBackend(scene, speed_scale=scale)
    twin.connect()
    try:
        backend.attach_twin(twin)
        observer = TrialObserver(twin, ctx.rig, ctx.kin, ctx.world)
        ticklog.offset = recorder.offset = first.ticks

        gaps: list[float] = []

        def hook(tick: int, record: dict[str, Any]) -> None:
            observer(tick, record)
            gaps.append(float(np.abs(twin.read_state().q - np.asarray(record["q"])).max()))
            recorder(tick, record)

        rest = None if max_seconds is None else max(max_seconds - first.sim_seconds, 1e-3)
        second = Controller(ctx, ticklog, realtime=False, on_tick=hook).run(actions[1:], rest)
        try:
            m = final_metrics(task, second, observer, ticklog, twin, ctx)
            summary["twin"] = {k: getattr(m, k) for k in (
                "success", "failure", "whole_arm_ratio", "upper_arm_ratio", "crossed", "pierced",
                "peak_contact_force_n")}
        except RobodressError as exc:
            summary["twin"] = {"error": str(exc)}
        if gaps:  # how far the twin's rig and the servos drifted apart [rad]
            summary["twin"].update(pose_gap_max=max(gaps), pose_gap_median=float(np.median(gaps)))
    finally:
        backend.twin = None
        twin.close()
    return _merge(first, second)


def _exit_code(result: RunResult, backend: HilBackend, keys: StopKeys) -> int:
    if keys.event.is_set() and result.failure is not None:
        return EXIT_OPERATOR
    if result.completed and result.failure is None and backend.stop_report is None:
        return EXIT_OK
    return EXIT_FAULT


def _result_json(r: RunResult) -> dict[str, Any]:
    return {"completed": r.completed, "failure": r.failure, "reason": r.reason,
            "ticks": r.ticks, "session_seconds": r.sim_seconds, "wall_seconds": r.wall_seconds,
            "overruns": r.overruns, "clips": r.clips,
            "actions": [o.__dict__ for o in r.outcomes]}


def add_run_arguments(parser: Any) -> None:
    """The options of ``robodress run`` (for the CLI's subparser)."""
    parser.add_argument("--hw", required=True, help="hardware config (hw_config/*.yaml)")
    parser.add_argument("--task", required=True, help="a shipped task's name or a task file")
    parser.add_argument("--speed-scale", type=float,
                        help="fraction of the speed limits (default: 0.5 on a rig's first "
                        "session, else 1)")
    parser.add_argument("--yes", action="store_true", help="start without asking")
    parser.add_argument("--max-seconds", type=float, help="end the session after this long")
    parser.add_argument("--port", help="serial port (overrides the config's)")
    parser.add_argument("--runs", help="folder for run folders (default: ./runs)")
    parser.add_argument("--latency-ms", type=float, help="adapter latency [ms]")
    parser.add_argument("--slack-ms", type=float, default=1.0, help="packet timeout slack [ms]")


def main_run(args: Any) -> int:
    """``robodress run``: :func:`run_session` with the options of :func:`add_run_arguments`."""
    return run_session(args.hw, args.task, args.speed_scale, args.yes, args.max_seconds,
                       args.port, None, runs_root=Path(args.runs) if args.runs else None,
                       latency_ms=args.latency_ms, slack_ms=args.slack_ms)
