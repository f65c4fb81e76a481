"""``robodress demo`` and ``robodress sim``: one task in the twin, with progress and a verdict.

Writes a run folder (see :mod:`robodress.control.runfolder`) and prints the verdict:
success, the dressing ratios, the failure class and the times.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from robodress.cloth.limb_link import OFF_THE_END
from robodress.cloth.success import PIERCE_DEPTH
from robodress.control import runfolder, tasks
from robodress.control.hil.shadow import SHADOW_TOLERANCE
from robodress.control.metrics import SPEED_TOLERANCE
from robodress.control.report import joint_panels, plot_run
from robodress.control.session import TrialVariation, run_trial
from robodress.control.task_check import check_resolution, check_task
from robodress.model import load_rig

log = logging.getLogger(__name__)

VERDICT_KEYS = (
    "success",
    "whole_arm_ratio",
    "upper_arm_ratio",
    "failure",
    "reason",
    "linked",
    "past_shoulder_m",
    "sim_seconds",
    "wall_seconds",
    "max_accel_ratio",
    "give_ways",
)


class _Progress:
    """A progress bar over the action queue, showing the current action and sim time."""

    def __init__(self, task: tasks.Task, enabled: bool, heading: str = "") -> None:
        self.labels = [f"{i}:{a.type}" for i, a in enumerate(task.actions)]
        self.enabled = enabled
        self.heading = heading
        self.bar: tqdm | None = None  # drawn at the first tick: nothing before motion
        self.current = None

    def __call__(self, tick: int, record: dict[str, Any]) -> None:
        if self.bar is None:
            if self.enabled and self.heading:
                print(self.heading, file=sys.stderr)
            self.bar = tqdm(
                total=len(self.labels),
                unit="action",
                disable=not self.enabled,
                file=sys.stderr,
                bar_format="{l_bar}{bar:20}| {n}/{total} [{elapsed}]",
            )
        label = record["action"]
        if label != self.current:
            if self.current is not None:
                self.bar.update(1)
            self.current = label
        self.bar.set_description(f"{label:<10} t={record['t']:5.2f} s", refresh=False)
        if tick % 25 == 0:  # a line every half second of sim time, not every tick
            self.bar.refresh()

    def close(self, completed: bool) -> None:
        if self.bar is None:
            return
        if completed:
            self.bar.update(self.bar.total - self.bar.n)
        self.bar.close()


def _video_observer(path: Path | None, quiet: bool):  # noqa: ANN202 - a TickObserver or None
    if path is None:
        return None
    try:
        from robodress.hal.sim.video import VideoRecorder
    except ImportError:
        return None
    try:
        return VideoRecorder(path)
    except Exception as exc:  # noqa: BLE001 - GL backends fail in many ways; report and go on
        if not quiet:
            print(f"robodress: no video ({exc}); the run goes on without it", file=sys.stderr)
        return None


def run_in_twin(
    task_name: str,
    seed: int = 0,
    n_vertices: int | None = None,
    runs_root: Path | None = None,
    video: str | None = None,
    viewer: bool = False,
    studio: bool = False,
    realtime: bool = False,
    quiet: bool = False,
) -> dict[str, Any]:
    """Run a task in the twin; returns the verdict (and writes the run folder).

    The task (and ``n_vertices``) is checked against the rig and the scene first: a
    refused task leaves no run folder and draws no progress bar.

    Raises:
        ConfigError: The task or ``n_vertices`` is refused (nothing ran).
    """
    path = tasks.resolve_task_path(task_name)
    task = tasks.load_task(path)
    rig = load_rig(task.rig)
    check_task(task, path, rig)
    check_resolution(task, n_vertices)
    run_dir = runfolder.new_run_dir(task.name, runs_root)
    video_path = Path(video) if video else run_dir / "video.mp4"
    recorder = _video_observer(video_path, quiet)
    if viewer or studio:
        from robodress.hal.sim.viewers import open_viewer  # the twin's viewers

        recorder = open_viewer(studio=studio)
    progress = _Progress(
        task, enabled=not quiet, heading=f"robodress: {task.name} in the MuJoCo twin -> {run_dir}"
    )
    t0 = time.perf_counter()
    completed = False
    try:
        metrics, ticklog = run_trial(
            task,
            path,
            TrialVariation(n_vertices=n_vertices),
            seed,
            run_dir,
            recorder,
            realtime,
            on_tick=progress,
            rig=rig,
        )
        completed = True
    finally:
        progress.close(completed=completed)
        if recorder is not None:
            recorder.close()
        if not completed and progress.bar is None:
            runfolder.remove_unused(run_dir)  # an error before motion leaves no run folder
    m = metrics.to_json()
    rig_q = [r for r in ticklog.records if "q" in r]
    header = next((r["header"] for r in ticklog.records if "header" in r), {})
    plot = plot_run(
        rig_q,
        header.get("joints", rig.joint_names),
        rig.q_min,
        rig.q_max,
        m["actions"],
        run_dir / "plot.png",
        title=f"{task.name}: " + ("dressed" if m["success"] else f"failed ({m['failure']})"),
        panels=joint_panels(rig),
    )
    summary = {
        "task": task.name,
        "task_file": str(path),
        "seed": seed,
        **m,
        "files": {
            "ticks": "ticks.jsonl",
            "plot": plot.name,
            "video": video_path.name if video_path.exists() else None,
        },
        "total_wall_seconds": time.perf_counter() - t0,
    }
    runfolder.write_summary(run_dir, summary)
    verdict = {k: m[k] for k in VERDICT_KEYS}
    verdict["run_dir"] = str(run_dir)
    if not quiet:
        _print_verdict(task, m, run_dir, video_path if video_path.exists() else None)
    return verdict


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def verdict_lines(task: tasks.Task, m: dict[str, Any]) -> list[str]:
    """The verdict a person reads: each figure with its unit and, where one exists, its bar."""
    feature, need = task.success.feature, task.success.min_whole_arm_ratio
    word = "DRESSED" if m["success"] else f"NOT DRESSED ({m['failure']}: {m['reason']})"
    if m["linked"]:
        where = m["past_shoulder_m"]
        side = "past" if where > 0 else "below"
        on = (
            f"yes, once around it; it crosses the arm's axis {abs(where) * 100:.1f} cm {side} "
            f"the shoulder (off the end beyond {OFF_THE_END * 100:.0f} cm past)"
        )
    else:
        on = "no (its loop does not go around the arm's axis)"
    lines = [
        f"verdict: {word}",
        f"  {feature} around the arm: {on}",
        f"  whole-arm ratio {m['whole_arm_ratio']:.2f} (needs >= {need:.2f})   upper-arm ratio "
        f"{m['upper_arm_ratio']:.2f}   sleeve on arm {m['sleeve_on_arm_m']:.2f} m from the wrist",
    ]
    aligns = any(a.type == "align" for a in task.actions)
    if aligns and task.success.require_crossing:
        lines.append(
            f"  hand through the {feature} during alignment: {_yes(m['crossed'])} (required)"
        )
    lines += [
        f"  pierced: {_yes(m['pierced'])} (a cloth edge running {PIERCE_DEPTH * 100:.0f} cm or "
        "more inside a limb)",
        f"  safety: {m['safety_violations']} speed violations (ticks above "
        f"{SPEED_TOLERANCE:.2f} of a limit; max {m['max_speed_ratio']:.2f} of the limit), "
        f"{m['safety_clips']} clipped ticks; acceleration max {m['max_accel_ratio']:.2f} of "
        f"the limit ({m['give_ways']} give-ways, must be 0)",
        f"  clearance (robot to robot and to the body; < 0 is overlap): min "
        f"{m['min_clearance_m'] * 1e3:.3f} mm measured, {m['min_command_clearance_m'] * 1e3:.3f} "
        f"mm commanded (a hardware session refuses {SHADOW_TOLERANCE * 1e3:g} mm of overlap)",
        f"  cloth: peak contact force {m['peak_contact_force_n']:.2f} N "
        f"({m['seconds_above_2n']:.2f} s above 2 N), peak edge stretch "
        f"{m['peak_stretch_ratio']:.2f} x its rest length",
        f"  time: {m['sim_seconds']:.1f} s simulated in {m['wall_seconds']:.1f} s of wall time",
    ]
    return lines


def _print_verdict(task: tasks.Task, m: dict[str, Any], run_dir: Path, video: Path | None) -> None:
    lines = [
        *verdict_lines(task, m),
        *(
            [
                f"  camera: {cam['frames']} frames ({cam['rejected']} rejected), "
                f"{cam['frame_ms_median']:.1f} ms per frame to the estimated mesh (median)"
            ]
            if (cam := m.get("camera")) and cam.get("frame_ms_median") is not None
            else []
        ),
        "  actions: " + ", ".join(f"{a['label']} {a['status']}" for a in m["actions"]),
        f"  run folder: {run_dir} (ticks.jsonl, summary.json, plot.png"
        + (", video.mp4)" if video else ")"),
    ]
    print("\n".join(lines))
