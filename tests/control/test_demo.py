"""The README's main job: the full `sleeve` task (about 500 vertices) in the twin."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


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
    assert 0.0 <= verdict["upper_arm_ratio"] <= 1.0
    assert verdict["sim_seconds"] > 1.0 and verdict["wall_seconds"] > 0.0


def test_the_run_folder_has_log_summary_and_plot(sleeve_run):
    _, runs = sleeve_run
    (run_dir,) = list(runs.iterdir())
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["safety_violations"] == 0
    assert summary["max_speed_ratio"] <= 1.02
    assert [a["status"] for a in summary["actions"]] == ["done"] * len(summary["actions"])
    assert (run_dir / "plot.png").stat().st_size > 10_000
    lines = (run_dir / "ticks.jsonl").read_text().splitlines()
    assert "header" in json.loads(lines[0])
    tick = json.loads(lines[1])
    assert {"tick", "t", "action", "q", "qd", "q_cmd", "clipped", "step_ms", "tick_ms"} <= set(tick)


def test_a_camera_task_is_refused_until_the_perception_layer_exists(tmp_path):
    from robodress.control.tasks import TASKS_DIR

    text = (
        (TASKS_DIR / "sleeve.yaml").read_text().replace("cloth_source: sim", "cloth_source: camera")
    )
    task = tmp_path / "camera.yaml"
    task.write_text(text)
    out = subprocess.run(
        [sys.executable, "-m", "robodress.cli", "sim", str(task), "--runs", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert "perception" in out.stderr and "cloth_source" in out.stderr
