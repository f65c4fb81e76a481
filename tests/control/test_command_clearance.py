"""Commands stay where the IK and the planner certified them, across action boundaries."""

from __future__ import annotations

import numpy as np

from robodress.control.session import TrialVariation, pose_vector, run_trial
from robodress.control.tasks import load_task, resolve_task_path
from robodress.model import MujocoKinematics, load_rig


def test_alignment_ends_without_braking_into_the_other_arm():
    # Sleeve seed 12 of the evaluation: the hand aligns sliding along the clamp's spheres.
    # Braking within the acceleration bound after the crossing carried the command 2.1 mm
    # into them over the next ticks (more than the hardware shadow's 2 mm tolerance).
    path = resolve_task_path("sleeve")
    task = load_task(path)
    rig = load_rig(task.rig)
    q0 = pose_vector(rig, rig.home, task.poses[task.start_pose])
    rng = np.random.default_rng(1000 + 12)
    variation = TrialVariation.sample(rng, rig, MujocoKinematics(rig), q0, "l_clamp")
    task = task.model_copy(update={"actions": task.actions[:3]})  # approach, align, stretch
    metrics, log = run_trial(task, path, variation, seed=12, rig=rig)
    assert metrics.actions[1]["status"] == "done", metrics.reason
    assert metrics.min_command_clearance_m >= -1e-5
    align_ticks = [r for r in log.records if r.get("action") == "1:align"]
    after = [r for r in log.records if r.get("action") == "2:stretch"]
    # The first command after the crossing is the last alignment command: no overshoot.
    np.testing.assert_array_equal(after[0]["q_cmd"], align_ticks[-1]["q_cmd"])
