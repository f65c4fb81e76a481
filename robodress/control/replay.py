"""``robodress replay RUN``: show a recorded run again in the twin (viewer or video).

The twin is deterministic, so feeding it the logged commands tick by tick, with the
logged grips and releases, reproduces the run; each logged pose is checked against
the replayed one so a replay that drifts from the record says so, and by how much.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from robodress.control import runfolder, tasks
from robodress.control.session import TrialVariation, pose_vector, scene_params
from robodress.control.ticklog import read_ticklog
from robodress.errors import ConfigError
from robodress.model import load_rig

log = logging.getLogger(__name__)

DRIFT_WARNING = 0.01  # [rad] replayed vs. logged joint positions


def drift_message(drift: float, joint: str, t: float) -> str:
    """What a replay's largest drift from the record means, for the person watching it."""
    return (
        f"the replay drifted {drift:.3f} rad from the record ({joint} at t = {t:.2f} s; "
        f"warned above {DRIFT_WARNING:g} rad). Only the commands and the grips are replayed, "
        "not the cloth's or the contacts' own state, and here the rig moved differently "
        "under the same commands: the video shows the run's commands, not exactly its motion. "
        "The run's measurements and verdict are those in ticks.jsonl and summary.json"
    )


def replay_run(
    run_dir: Path, video: str | None = None, viewer: bool = False, progress: bool = True
) -> Path | None:
    """Replay ``run_dir``; returns the video path when one was written.

    With ``progress`` a bar over the recorded ticks goes to stderr.
    """
    from robodress.hal.sim import SimBackend, build_scene
    from robodress.hal.sim.video import VideoRecorder
    from robodress.hal.sim.viewers import open_viewer

    if not (run_dir / "ticks.jsonl").is_file() or not (run_dir / "summary.json").is_file():
        raise ConfigError(run_dir, None, "not a run folder (needs ticks.jsonl and summary.json)")
    summary = runfolder.read_summary(run_dir)
    header, ticks = read_ticklog(run_dir / "ticks.jsonl")
    task = tasks.load_task(summary["task_file"])
    rig = load_rig(task.rig)
    fields = TrialVariation.__dataclass_fields__
    logged = header.get("variation", {})
    variation = TrialVariation(**{k: v for k, v in logged.items() if k in fields})
    q_start = pose_vector(rig, rig.home, task.poses[task.start_pose])
    if variation.start_delta:
        q_start = rig.clip_to_limits(q_start + np.asarray(variation.start_delta))
    scene = build_scene(scene_params(task, variation, q_start), rig=rig)
    out = None
    if viewer:
        observer = open_viewer()
    else:
        out = Path(video) if video else run_dir / "replay.mp4"
        observer = VideoRecorder(out)
    drift, worst = 0.0, (0, 0.0)
    bar = tqdm(ticks, unit="tick", disable=not progress, file=sys.stderr, desc="replay")
    with SimBackend(scene, video=observer) as backend:
        for record in bar:
            info = record.get("info", {})
            if "grip" in info:
                effector, feature = info["grip"].split(":", 1)
                backend.grip(effector, feature)
            if "release" in info:
                backend.release(info["release"])
            gap = np.abs(backend.read_state().q - record["q"])
            if gap.max() > drift:
                drift, worst = float(gap.max()), (int(np.argmax(gap)), float(record["t"]))
            # A tick log keeps the speed and acceleration limits (it is checked when it is
            # closed), so the filter passes every recorded command unchanged.
            backend.send_positions(np.asarray(record["q_cmd"]))
            backend.wait_for_tick()
    bar.close()
    observer.close()
    log.info("replay: at most %.4f rad from the record", drift)
    if drift > DRIFT_WARNING:
        log.warning("%s", drift_message(drift, header["joints"][worst[0]], worst[1]))
    return out if out is not None and out.exists() else None
