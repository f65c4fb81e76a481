"""``robodress replay RUN``: show a recorded run again in the twin (viewer or video).

The twin is deterministic, so feeding it the logged commands tick by tick, with the
logged grips and releases, reproduces the run; each logged pose is checked against
the replayed one so a replay that drifts from the record says so.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from robodress.control import runfolder, tasks
from robodress.control.session import TrialVariation, pose_vector, scene_params
from robodress.control.ticklog import read_ticklog
from robodress.errors import ConfigError
from robodress.model import load_rig

log = logging.getLogger(__name__)

DRIFT_WARNING = 0.01  # [rad] replayed vs. logged joint positions


def replay_run(run_dir: Path, video: str | None = None, viewer: bool = False) -> Path | None:
    """Replay ``run_dir``; returns the video path when one was written."""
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
    drift = 0.0
    with SimBackend(scene, video=observer) as backend:
        for record in ticks:
            info = record.get("info", {})
            if "grip" in info:
                effector, feature = info["grip"].split(":", 1)
                backend.grip(effector, feature)
            if "release" in info:
                backend.release(info["release"])
            drift = max(drift, float(np.max(np.abs(backend.read_state().q - record["q"]))))
            backend.send_positions(np.asarray(record["q_cmd"]))
            backend.wait_for_tick()
    observer.close()
    if drift > DRIFT_WARNING:
        log.warning("the replay drifted %.3f rad from the record", drift)
    return out if out is not None and out.exists() else None
