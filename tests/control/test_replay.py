"""``robodress replay``: the twin fed the logged commands reproduces the run."""

from __future__ import annotations

import logging
import re

import pytest

from robodress.control.replay import DRIFT_WARNING, drift_message, replay_run
from robodress.control.run import run_in_twin


@pytest.mark.slow
def test_a_replay_follows_the_record(tmp_path, caplog):
    verdict = run_in_twin("assist", runs_root=tmp_path, video=str(tmp_path / "run.mp4"),
                          quiet=True)  # fmt: skip
    caplog.set_level(logging.INFO, logger="robodress.control.replay")
    replay_run(tmp_path / verdict["run_dir"].split("/")[-1], video=str(tmp_path / "r.mp4"),
               progress=False)  # fmt: skip
    (drift,) = [float(m) for m in re.findall(r"at most ([0-9.]+) rad", caplog.text)]
    assert drift < DRIFT_WARNING, caplog.text
    assert "drifted" not in caplog.text


def test_the_drift_warning_says_what_it_means():
    text = drift_message(0.085, "r_shoulder_roll", 2.92)
    assert "0.085 rad" in text and "r_shoulder_roll at t = 2.92 s" in text
    assert f"warned above {DRIFT_WARNING:g} rad" in text and "summary.json" in text
