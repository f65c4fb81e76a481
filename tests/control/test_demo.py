"""The README's main job: the full `sleeve` task (about 500 vertices) in the twin."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from robodress.cloth.limb_link import OFF_THE_END


@pytest.fixture(scope="module")
def sleeve_run(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    out = subprocess.run(
        [sys.executable, "-m", "robodress.cli", "sim", "sleeve", "--json", "--runs", str(runs)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    return out, runs


def test_the_sleeve_task_dresses_the_arm(sleeve_run):
    out, _ = sleeve_run
    assert out.returncode == 0, out.stderr[-2000:]
    verdict = json.loads(out.stdout.strip().splitlines()[-1])
    assert verdict["success"] is True
    assert verdict["failure"] is None
    assert verdict["whole_arm_ratio"] >= 0.8
    # Unclamped: the armhole ends at the shoulder, within the off-the-end bound past it.
    assert verdict["linked"] is True
    assert 0.5 <= verdict["upper_arm_ratio"]
    summary = json.loads((Path(verdict["run_dir"]) / "summary.json").read_text())
    assert -0.05 <= summary["past_shoulder_m"] <= OFF_THE_END
    assert verdict["sim_seconds"] > 1.0 and verdict["wall_seconds"] > 0.0


def test_the_run_folder_has_log_summary_and_plot(sleeve_run):
    _, runs = sleeve_run
    (run_dir,) = list(runs.iterdir())
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["safety_violations"] == 0
    assert summary["max_speed_ratio"] <= 1.02
    # Every command inside the acceleration limits, the filter never giving way.
    assert summary["max_accel_ratio"] <= 1.0 and summary["give_ways"] == 0
    from robodress.control.ticklog import check_ticklog

    check = check_ticklog(run_dir / "ticks.jsonl")  # the written log, checked again
    lines = (run_dir / "ticks.jsonl").read_text().splitlines()
    assert check.ok and check.ticks == len(lines) - 1, check.violations
    assert [a["status"] for a in summary["actions"]] == ["done"] * len(summary["actions"])
    assert (run_dir / "plot.png").stat().st_size > 10_000
    lines = (run_dir / "ticks.jsonl").read_text().splitlines()
    assert "header" in json.loads(lines[0])
    tick = json.loads(lines[1])
    assert {"tick", "t", "action", "q", "qd", "q_cmd", "clipped", "step_ms", "tick_ms"} <= set(tick)


def test_a_camera_task_aligns_on_the_estimate_and_logs_its_frames(tmp_path):
    from robodress.control.session import run_trial
    from robodress.control.tasks import load_task
    from robodress.control.ticklog import read_ticklog

    task = load_task("sleeve")
    short = task.model_copy(
        update={"cloth_source": "camera", "actions": task.actions[:1], "name": "camera"}
    )
    frames = []
    metrics, _ = run_trial(
        short, run_dir=tmp_path, on_frame=lambda f, e, b: frames.append((f.stamp, e.ok))
    )
    assert metrics.camera is not None and metrics.camera["frames"] == len(frames) > 10
    assert metrics.camera["prior_ms_median"] > 0  # the shipped sleeve runs the physics prior
    assert all(ok for _, ok in frames)
    _, ticks = read_ticklog(tmp_path / "ticks.jsonl")
    logged = [t["camera"] for t in ticks if "camera" in t]
    assert len(logged) == len(frames) and logged[0]["points"] > 0
