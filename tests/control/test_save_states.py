"""``benchmarks/dressing_eval.py --save-states DIR``: one folder per trial, in the format."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from robodress.cloth import limb_link
from robodress.control.end_state import EndState

ROOT = Path(__file__).parents[2]


def test_save_states_writes_ticks_summary_and_end_state(tmp_path):
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "dressing_eval.py"), "--task", "assist",
         "--trials", "1", "--seed", "3", "--workers", "1", "--json",
         "--save-states", str(tmp_path / "states")],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    (trial,) = list((tmp_path / "states").iterdir())
    assert trial.name == "assist-seed3"
    assert {p.name for p in trial.iterdir()} == {"ticks.jsonl", "summary.json", "final.npz"}
    lines = (trial / "ticks.jsonl").read_text().splitlines()
    header = json.loads(lines[0])["header"]
    assert header["task"] == "assist" and header["seed"] == 3
    ticks = [json.loads(line) for line in lines[1:]]
    assert len(ticks) > 50 and {"tick", "t", "q", "q_cmd", "action"} <= set(ticks[-1])
    summary = json.loads((trial / "summary.json").read_text())
    assert summary["feature"] == "armhole" and summary["seed"] == 3
    assert {"success", "failure", "whole_arm_ratio", "linked", "variation"} <= set(summary)

    with np.load(trial / "final.npz") as z:
        names = set(z.files)
        n = len(z["cloth_vertices"])
        assert z["cloth_vertices"].shape == (n, 3) and z["rest_vertices"].shape == (n, 3)
        assert z["faces"].shape[1] == 3 and z["faces"].max() == n - 1
        assert z["limb"].shape == (4, 3) and z["limb_radii"].shape == (3,)
    assert {"loop_armhole", "loop_cuff", "loop_armhole_target"} <= names
    state = EndState.load(trial / "final.npz")
    # the mannequin's arm: hand tip, wrist, elbow, shoulder 9, 28 and 32 cm apart
    np.testing.assert_allclose(np.linalg.norm(np.diff(state.limb, axis=0), axis=1),
                               [0.09, 0.28, 0.32], atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(state.limb_radii, [0.035, 0.04, 0.05])
    # the verdict can be recomputed from the saved state alone
    link = limb_link(state.cloth_vertices[state.loops[summary["feature"]]], state.limb)
    assert link.linked == summary["linked"]
    assert link.whole_arm_ratio == summary["whole_arm_ratio"]
