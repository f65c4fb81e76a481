"""A run folder: everything one run leaves behind, in one place a person can open.

``runs/<task>-<timestamp>/`` holds ``ticks.jsonl`` (the tick log, see
:mod:`robodress.control.ticklog`), ``summary.json`` (the verdict and metrics),
``plot.png`` (joint trajectories, alignment distance, action timeline) and, when an
offscreen GL exists, ``video.mp4``.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

DEFAULT_RUNS_DIR = Path("runs")


def new_run_dir(task_name: str, root: Path | None = None) -> Path:
    """A fresh, timestamped run folder under ``root`` (``./runs`` by default)."""
    root = DEFAULT_RUNS_DIR if root is None else root
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = root / f"{task_name}-{stamp}"
    n = 1
    while path.exists():
        n += 1
        path = root / f"{task_name}-{stamp}-{n}"
    path.mkdir(parents=True)
    return path


def remove_unused(run_dir: Path) -> None:
    """Delete a run folder nothing ran in: empty, or a tick log with its header alone."""
    ticks = run_dir / "ticks.jsonl"
    if any(f != ticks for f in run_dir.iterdir()):
        return
    if ticks.exists() and len(ticks.read_text().splitlines()) > 1:
        return
    shutil.rmtree(run_dir)


def write_summary(run_dir: Path, summary: dict[str, Any]) -> Path:
    path = run_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return path


def read_summary(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / "summary.json").read_text())
