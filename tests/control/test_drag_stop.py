"""A drag stops with the opening at the shoulder, not where its plan ends."""

from __future__ import annotations

import numpy as np

from robodress.actions import traverse
from robodress.control.session import TrialVariation, run_trial
from robodress.control.tasks import load_task, resolve_task_path


def test_a_drag_planned_past_the_shoulder_stops_at_it(monkeypatch):
    # Plan the sleeve's drag 15 cm past the shoulder: without the watch on the opening the
    # rim comes off the end of the arm (tests/data/sleeve_dragged_15cm_past_shoulder_*).
    plain = traverse.Drag.path_nodes

    def overshoot(self, ctx, q, offset):
        nodes = plain(self, ctx, q, offset)
        last = nodes[-1] - nodes[-2]
        return [*nodes, nodes[-1] + 0.15 * last / np.linalg.norm(last)]

    monkeypatch.setattr(traverse.Drag, "path_nodes", overshoot)
    path = resolve_task_path("sleeve")
    task = load_task(path)
    m, log = run_trial(task, path, TrialVariation(n_vertices=528), seed=0)
    assert m.success, (m.failure, m.reason)
    assert m.linked and -0.05 < m.past_shoulder_m < 0.0
    # the drag's own ticks (the controller's stop ramp after it logs a `stop` field)
    drag = [r["info"] for r in log.records if r.get("kind") == "drag" and not r.get("stop")]
    assert any(r.get("stop") for r in log.records if r.get("kind") == "drag")
    # watched on the way (the opening trails the clamp), stopped at 2 cm below the shoulder
    assert all("opening_below_shoulder" in i and "held_below_shoulder" in i for i in drag[1:])
    # stopped on the first tick where the clamp's rest point (after braking) is 2 cm below
    # the shoulder (the logged figures are rounded to 0.1 mm)
    assert drag[-1]["held_below_shoulder"] <= 0.02
    assert all(i["held_below_shoulder"] >= 0.02 for i in drag[1:-1])
    assert drag[-1]["opening_below_shoulder"] > drag[-1]["held_below_shoulder"]
    assert drag[-1]["progress"] < 0.9  # well before the plan's end
