"""What a newcomer reads: the verdict's figures and the plot's panels."""

from __future__ import annotations

import numpy as np

from robodress.control import tasks
from robodress.control.report import joint_panels, limit_spans, plot_run
from robodress.control.run import verdict_lines
from robodress.model import load_rig


def metrics(**over):
    m = {
        "success": True, "failure": None, "reason": "", "whole_arm_ratio": 0.9512,
        "upper_arm_ratio": 0.91, "sleeve_on_arm_m": 0.57, "linked": True,
        "past_shoulder_m": -0.014, "crossed": False, "pierced": False, "safety_violations": 0,
        "max_speed_ratio": 0.97, "safety_clips": 0, "min_clearance_m": 0.025e-3,
        "min_command_clearance_m": 0.005e-3, "peak_contact_force_n": 2.5,
        "seconds_above_2n": 0.7, "peak_stretch_ratio": 2.67, "sim_seconds": 8.0,
        "wall_seconds": 20.0, "max_accel_ratio": 0.999, "give_ways": 0,
    }  # fmt: skip
    return {**m, **over}


def test_the_verdict_shows_figures_with_threshold_and_unit():
    assist = tasks.load_task(tasks.resolve_task_path("assist"))
    text = "\n".join(verdict_lines(assist, metrics()))
    assert "whole-arm ratio 0.95 (needs >= 0.67)" in text
    assert "min 0.025 mm measured, 0.005 mm commanded" in text  # not "0.0 mm"
    assert "refuses 2 mm" in text and "2.67 x its rest length" in text
    assert "1.4 cm below the shoulder" in text
    assert "acceleration max 1.00 of the limit (0 give-ways, must be 0)" in text
    assert "crossed" not in text and "during alignment" not in text  # assist needs no crossing
    sleeve = tasks.load_task(tasks.resolve_task_path("sleeve"))
    text = "\n".join(verdict_lines(sleeve, metrics(crossed=True)))
    assert "hand through the armhole during alignment: yes (required)" in text
    off = metrics(success=False, failure="folded", reason="r", linked=False, past_shoulder_m=None)
    assert "does not go around the arm" in "\n".join(verdict_lines(sleeve, off))


def test_one_panel_per_arm_and_one_for_the_gripper(tmp_path):
    rig = load_rig()
    panels = joint_panels(rig)
    names = [[rig.joint_names[j] for j in p.joints] for p in panels]
    assert [p.title for p in panels] == ["arm of l_clamp", "arm of r_hand", "gripper"]
    assert all(n.startswith("l_") for n in names[0]) and len(names[0]) == 6
    assert all(n.startswith("r_") for n in names[1]) and len(names[1]) == 6
    assert names[2] == ["l_clamp"]
    t = np.arange(0, 2, 0.02)
    q = np.tile(rig.home, (len(t), 1))
    j = rig.joint_index("l_wrist_pitch")
    q[50:, j] = rig.q_min[j]  # on its limit for the last second
    ticks = [{"t": float(a), "q": list(b), "info": {}} for a, b in zip(t, q)]
    out = plot_run(ticks, rig.joint_names, rig.q_min, rig.q_max, [], tmp_path / "p.png",
                   panels=panels)  # fmt: skip
    assert out.stat().st_size > 10_000
    assert limit_spans(t, q[:, j], rig.q_min[j], 0.01) == [(1.0, 2.0)]
