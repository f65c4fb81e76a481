"""Dressing metrics: the failure classes and measured speeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robodress.control import metrics
from robodress.errors import HardwareError, IKError, RobodressError, SafetyError, SimulationError
from robodress.failures import Failure, failure_of


def test_failure_classes_are_strings_with_the_documented_values():
    assert Failure.OFF_THE_END == "off the end"
    assert f"{Failure.PLANNING}" == "IK or planning failure"
    assert {f.value for f in Failure} >= {
        "miss", "caught", "pierced", "folded", "off the end", "blocked", "timeout",
        "overrun", "hardware fault", "safety stop", "error", "sim diverged",
    }  # fmt: skip


def test_speed_report_counts_ticks_over_102_percent():
    dt = 0.02
    v_max = np.array([1.0, 2.0])
    q = np.cumsum(np.array([[0.0, 0.0], [0.02, 0.0], [0.0202, 0.0], [0.021, 0.0]]), axis=0)
    rep = metrics.speed_report(q, v_max, dt)
    assert rep.violations == 1 and rep.worst_joint == 0
    assert abs(rep.max_ratio - 1.05) < 1e-9


def test_the_readme_lists_every_failure_class():
    readme = (Path(__file__).parents[2] / "README.md").read_text()
    start = readme.index("(`robodress.failures.Failure`)")
    listed = " ".join(readme[start : readme.index("Also measured", start)].split())
    assert all(f.value in listed for f in Failure), [f.value for f in Failure if f not in listed]


def test_errors_map_onto_failure_classes():
    assert failure_of(IKError("x")) is Failure.PLANNING
    assert failure_of(SimulationError("x")) is Failure.SIM_DIVERGED
    assert failure_of(HardwareError("x")) is Failure.HARDWARE_FAULT
    assert failure_of(SafetyError("x")) is Failure.SAFETY_STOP
    assert failure_of(RobodressError("x")) is Failure.ERROR
