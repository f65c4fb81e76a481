"""``robodress run``: one task on the servos, from the checks to the summary."""

from __future__ import annotations

import logging
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from robodress import options
from robodress.actions.base import ActionContext, ActionPrimitive
from robodress.actions.solvers import SolverCache
from robodress.actions.track import Track
from robodress.control import runfolder, tasks
from robodress.control.controller import Controller, RunResult
from robodress.control.hil.backend import HilBackend
from robodress.control.hil.keys import StopKeys
from robodress.control.hil.prepare import (
    EXIT_FAULT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_OPERATOR,
    EXIT_USAGE,
    cloth_needs,
    plan_lines,
    precheck,
    previous_sessions,
)
from robodress.control.hil.record import (
    SessionLog,
    TickRecorder,
    Ticks,
    merge,
    result_json,
    write_failed_reads,
)
from robodress.control.hil.rest import LeaveRest, exit_path, needs_exit
from robodress.control.hil.shadow import ShadowCheck
from robodress.control.session import (
    TrialObserver,
    TrialVariation,
    build_actions,
    final_metrics,
    pose_vector,
    scene_params,
    world_from_scene,
)
from robodress.control.task_check import check_task, task_world
from robodress.errors import ConfigError, RobodressError
from robodress.failures import failure_of
from robodress.hal.dynamixel.bus import DynamixelBus
from robodress.hal.dynamixel.config import load_hw_config
from robodress.model import MujocoKinematics, load_rig

log = logging.getLogger(__name__)

#: Speed scale of the first session on a rig (per hw_config and calibration).
FIRST_SESSION_SPEED = 0.5


def _ask_terminal(question: str) -> bool:
    try:
        return input(f"{question} [y/N] ").strip().lower() in ("y", "yes")
    except EOFError:
        return False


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
    # Every value and file is checked before a port is opened or a scene built.
    speed_scale = options.check("--speed-scale", speed_scale, options.fraction)
    max_seconds = options.check("--max-seconds", max_seconds, options.positive)
    latency_ms = options.check("--latency-ms", latency_ms, options.non_negative)
    slack_ms = options.check("--slack-ms", slack_ms, options.non_negative)
    runs_root = options.check("--runs", runs_root, options.folder)
    seed = options.check("--seed", seed, options.seed)
    task_path = tasks.resolve_task_path(task)
    t = tasks.load_task(task_path)
    camera_cloth = t.cloth_source == "camera"
    needs = cloth_needs(t)
    if needs and not twin and not camera_cloth:
        i, kind = needs[0]
        raise ConfigError(
            task_path,
            f"actions[{i}]",
            f"{kind} needs a cloth observation: the "
            "twin's cloth in lockstep, which this session was told not to run",
        )
    rig = load_rig(t.rig)
    check_task(t, task_path, rig)
    config = load_hw_config(hw_config, rig)
    if camera_cloth and config.file.camera is None:
        raise ConfigError(
            config.path,
            "camera",
            f"{task_path.name} has cloth_source: camera, but this hw_config has no camera "
            "entry (kind, serial, T_world_camera; see docs/hardware.md)",
        )
    q_start = pose_vector(rig, rig.home, t.poses[t.start_pose])
    scene = None
    if needs or camera_cloth:
        from robodress.hal.sim import build_scene  # noqa: PLC0415 - MuJoCo scenes only here

        scene = build_scene(scene_params(t, TrialVariation(), q_start), rig=rig)
        world = world_from_scene(scene, rig)
    else:
        world = task_world(t)
    root = (
        runs_root
        if runs_root is not None
        else (run_dir.parent if run_dir is not None else runfolder.DEFAULT_RUNS_DIR)
    )
    first = previous_sessions(root, config) == 0
    scale = speed_scale if speed_scale is not None else (FIRST_SESSION_SPEED if first else 1.0)
    port = port_override or config.file.port
    bus = DynamixelBus(port, config.file.baud, latency_ms=latency_ms, slack_ms=slack_ms)
    q_now = precheck(bus, config)
    kin = MujocoKinematics(rig)
    shadow = ShadowCheck(rig, kin, world.obstacles)
    backend = HilBackend(rig, config, shadow, bus=bus, speed_scale=scale)
    actions: list[ActionPrimitive] = []
    gap, parts = shadow.clearance(q_now)
    lim = backend.limits
    exit_lines = []
    if needs_exit(q_now, lim.q_min, lim.q_max, gap, shadow.tolerance):
        # A rest pose (in contact, or a joint a hair out of range): ramp out of it first.
        clear = lambda q: shadow.clearance(q)[0]  # noqa: E731
        path = exit_path(q_now, lim.q_min, lim.q_max, rig.arm_joint_indices, clear)
        actions.append(LeaveRest("0:leave_rest", rig.arm_joint_indices, clear, path=path))
        backend.leave_contact(q_now)
        exit_lines.append(
            f"  0 leave the rest pose ({parts} at {1e3 * gap:.1f} mm): {len(path) - 1} steps "
            "into range and out of contact, never closer"
        )
        q_now = path[-1]
    solvers = SolverCache(rig, max_obstacles=len(world.obstacles.radii))
    actions.append(Track("0:to_start", [q_start], rig.arm_joint_indices))
    n_start = len(actions)  # the moves to the start pose: the first phase of a session
    actions += build_actions(t, rig, solvers, q_start)
    lines, expected, extra = plan_lines(t, rig, backend, q_now, q_start)
    lines = exit_lines + lines
    print(
        f"robodress run: {t.name} on {len(config.joints)} servos at {port} "
        f"({config.file.baud} baud), speed scale {scale:g}"
        + (" (first session on this calibration)" if first and speed_scale is None else ""),
        file=out,
    )
    print("\n".join(lines), file=out)
    print(
        f"  expected >= {expected:.1f} s"
        + (f" (+ up to {extra:g} s)" if extra else "")
        + (f", at most {max_seconds:g} s" if max_seconds else ""),
        file=out,
    )
    print(
        "  speed limits [rad/s]: "
        + ", ".join(f"{n} {v:.2f}" for n, v in zip(rig.joint_names, backend.limits.v_max)),
        file=out,
    )
    for g in t.grips:
        print(f"  the task starts with the garment's {g.feature} held by {g.effector}", file=out)
    camera = None
    if camera_cloth:
        from robodress.perception.depthai_source import DepthaiCamera  # noqa: PLC0415

        print(f"  cloth: estimated from the camera at {t.camera.fps:g} fps", file=out)
        # Opened before anything moves: no camera, no motion.
        camera = DepthaiCamera.from_entry(config.file.camera, fps=t.camera.fps).open()
    elif scene is not None:
        print(
            "  cloth: the twin's, in lockstep (the session runs at the twin's pace, slower "
            "than real time)",
            file=out,
        )
    print("  stop: Enter or space (at this terminal), or Ctrl-C", file=out)
    if not yes and not confirm("switch torque on and start?"):
        if camera is not None:
            camera.close()
        print("aborted: nothing moved", file=out)
        return EXIT_OPERATOR
    run_dir = run_dir or runfolder.new_run_dir(f"hil-{t.name}", root)
    run_dir.mkdir(parents=True, exist_ok=True)
    session_log = SessionLog(run_dir)
    ticklog = Ticks(run_dir / "ticks.jsonl")
    ticklog.write(
        {
            "header": {
                "kind": "hil",
                "task": t.name,
                "task_file": str(task_path),
                "rig": str(rig.path),
                "joints": rig.joint_names,
                "dt": backend.control_dt,
                "v_max": backend.full_limits.v_max,
                "a_max": backend.full_limits.a_max,
                "seed": seed,
                "hw_config": str(hw_config),
                "port": port,
                "speed_scale": scale,
                "q_start": q_start.tolist(),
            }
        }
    )
    summary: dict[str, Any] = {
        "kind": "hil",
        "task": t.name,
        "task_file": str(task_path),
        "hw_config": str(config.path.resolve()),
        "calibration": str(config.calibration_path),
        "calibration_created": config.calibration.created,
        "port": port,
        "speed_scale": scale,
        "first_session": first,
        "max_seconds": max_seconds,
    }
    code, result = EXIT_FAULT, None
    with StopKeys(stop_event) as keys:
        recorder = TickRecorder(backend, run_dir / "bus.jsonl", keys)
        try:
            with backend:
                ctx = ActionContext(backend, rig, kin, world, np.random.default_rng(seed))
                if scene is None:
                    controller = Controller(ctx, ticklog, realtime=True, on_tick=recorder)
                    result = controller.run(actions, max_seconds)
                elif camera is not None:
                    backend.gripped.update({g.effector: g.feature for g in t.grips})
                    result = _run_with_camera(
                        ctx, scene, camera, actions, n_start, ticklog, recorder, max_seconds, t,
                        summary,
                    )
                else:
                    result = _run_lockstep(
                        ctx, scene, actions, n_start, ticklog, recorder, max_seconds, scale, t,
                        summary,
                    )
            code = _exit_code(result, backend, keys)
        except KeyboardInterrupt:
            code = EXIT_INTERRUPTED
            summary["reason"] = "interrupted (Ctrl-C twice)"
        except RobodressError as exc:
            summary.update(failure=failure_of(exc), reason=str(exc))
            log.error("session: %s", exc)
        finally:
            recorder.close()
            ticklog.close()
    report = backend.stop_report
    summary.update(result_json(result) if result is not None else {"completed": False})
    summary.update(
        exit_code=code,
        stop_report=str(report) if report else None,
        # The commands against the limits (the tick log's own check; faults excepted).
        max_accel_ratio=ticklog.check.max_accel_ratio,
        give_ways=backend.give_ways,
        events=[
            {"t": e.time, "kind": e.kind, "ids": list(e.ids), "detail": e.detail}
            for e in backend.events
        ],
        shadow={"checks": shadow.checks, "refusals": shadow.refusals},
        keepalive_cycles=backend.keepalive_cycles,
        failed_reads=write_failed_reads(run_dir / "failed_reads.jsonl", backend.bus_trace),
        files={"ticks": "ticks.jsonl", "bus": "bus.jsonl", "log": "session.log",
               "failed_reads": "failed_reads.jsonl"},
    )
    if code == EXIT_FAULT and summary.get("reason"):
        log.error("session stopped: %s", summary["reason"])
    session_log.close()
    runfolder.write_summary(run_dir, summary)
    word = {
        EXIT_OK: "done",
        EXIT_OPERATOR: "stopped by the operator",
        EXIT_INTERRUPTED: "interrupted",
    }.get(code, "STOPPED BY A FAULT")
    print(
        f"session {word}"
        + (f": {summary.get('reason')}" if summary.get("reason") else "")
        + f" -> {run_dir}",
        file=out,
    )
    return code


def _run_with_camera(
    ctx: ActionContext,
    scene: Any,
    camera: Any,
    actions: list[ActionPrimitive],
    n_start: int,
    ticklog: Ticks,
    recorder: TickRecorder,
    max_seconds: float | None,
    task: tasks.Task,
    summary: dict[str, Any],
) -> RunResult:
    """The move to the start, then the task with alignment on the camera's estimate.

    The estimator starts from the twin's settled garment in the task's initial pose
    (where the user hung it) and the task's grips; frames are fitted on a worker thread
    (:class:`~robodress.control.cloth_feed.ThreadedCameraClothFeed`).
    """
    import time  # noqa: PLC0415

    from robodress.control.cloth_feed import ThreadedCameraClothFeed  # noqa: PLC0415
    from robodress.hal.sim import SimBackend  # noqa: PLC0415

    backend: HilBackend = ctx.backend  # type: ignore[assignment]
    to_start = Controller(ctx, ticklog, realtime=True, on_tick=recorder)
    first = to_start.run(actions[:n_start], max_seconds)
    if not first.completed or first.failure is not None or first.reason:
        camera.close()
        return first
    with SimBackend(scene) as settled:
        start = settled.cloth_observation().vertices
    feed = ThreadedCameraClothFeed.for_scene(
        camera,
        scene,
        start,
        time.monotonic(),
        task.camera,
        ctx.kin,
        ctx.world.body_capsules,
        backend.control_dt,
        q=np.asarray(backend.read_state().q),
    )
    ctx.cloth = feed
    ticklog.offset = recorder.offset = first.ticks

    def hook(tick: int, record: dict[str, Any]) -> None:
        feed.tick(time.monotonic(), np.asarray(record["q"]), backend.gripped)
        recorder(tick, record)

    rest = None if max_seconds is None else max(max_seconds - first.sim_seconds, 1e-3)
    try:
        with feed:
            task_run = Controller(ctx, ticklog, realtime=True, on_tick=hook)
            second = task_run.run(actions[n_start:], rest)
    finally:
        ctx.cloth = None
        summary["camera"] = feed.stats.to_json()
    return merge(first, second)


def _run_lockstep(
    ctx: ActionContext,
    scene: Any,
    actions: list[ActionPrimitive],
    n_start: int,
    ticklog: Ticks,
    recorder: TickRecorder,
    max_seconds: float | None,
    scale: float,
    task: tasks.Task,
    summary: dict[str, Any],
) -> RunResult:
    """The move to the start in real time, then the task with the twin in lockstep."""
    from robodress.hal.sim import SimBackend  # noqa: PLC0415

    backend: HilBackend = ctx.backend  # type: ignore[assignment]
    to_start = Controller(ctx, ticklog, realtime=True, on_tick=recorder)
    first = to_start.run(actions[:n_start], max_seconds)
    if not first.completed or first.failure is not None or first.reason:
        return first
    twin = SimBackend(scene, speed_scale=scale)
    twin.connect()
    try:
        backend.attach_twin(twin)
        observer = TrialObserver(twin, ctx.rig, ctx.kin, ctx.world, task.success)
        ticklog.offset = recorder.offset = first.ticks

        gaps: list[float] = []

        def hook(tick: int, record: dict[str, Any]) -> None:
            observer(tick, record)
            gaps.append(float(np.abs(twin.read_state().q - np.asarray(record["q"])).max()))
            recorder(tick, record)

        rest = None if max_seconds is None else max(max_seconds - first.sim_seconds, 1e-3)
        second = Controller(ctx, ticklog, realtime=False, on_tick=hook).run(actions[n_start:], rest)
        try:
            m = final_metrics(task, second, observer, ticklog, twin, ctx)
            summary["twin"] = {
                k: getattr(m, k)
                for k in (
                    "success",
                    "failure",
                    "whole_arm_ratio",
                    "upper_arm_ratio",
                    "crossed",
                    "pierced",
                    "peak_contact_force_n",
                )
            }
        except RobodressError as exc:
            summary["twin"] = {"error": str(exc)}
        if gaps:  # how far the twin's rig and the servos drifted apart [rad]
            summary["twin"].update(pose_gap_max=max(gaps), pose_gap_median=float(np.median(gaps)))
    finally:
        backend.twin = None
        twin.close()
    return merge(first, second)


def _exit_code(result: RunResult, backend: HilBackend, keys: StopKeys) -> int:
    if keys.event.is_set() and result.failure is not None:
        return EXIT_OPERATOR
    if result.completed and result.failure is None and backend.stop_report is None:
        return EXIT_OK
    return EXIT_FAULT


def main_run(args: Any) -> int:
    """``robodress run``: :func:`run_session` with the options of ``add_run_arguments``.

    Errors are printed as one line: a refused config or task exits 2 (nothing moved),
    servos that are not ready exit 1.
    """
    try:
        return run_session(
            args.hw,
            args.task,
            args.speed_scale,
            args.yes,
            args.max_seconds,
            args.port,
            None,
            runs_root=Path(args.runs) if args.runs else None,
            latency_ms=args.latency_ms,
            slack_ms=args.slack_ms,
            seed=args.seed,
        )
    except ConfigError as exc:
        print(f"robodress run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except RobodressError as exc:
        print(f"robodress run: error: {exc}", file=sys.stderr)
        return EXIT_FAULT
