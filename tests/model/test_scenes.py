"""Every scene in sim/ loads and steps 2 s with random in-range controls, warning-free."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

SIM = Path(__file__).resolve().parents[2] / "sim"
SCENES = sorted(SIM.glob("**/scene*.xml"))


def test_the_sim_folder_follows_the_menagerie_layout():
    rig = SIM / "reference_rig"
    assert (rig / "robot.xml").is_file() and (rig / "scene.xml").is_file()
    assert "## Where the numbers come from" in (rig / "README.md").read_text()


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: str(p.relative_to(SIM)))
def test_scene_steps_with_random_controls_without_warnings(scene):
    m = mujoco.MjModel.from_xml_path(str(scene))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0) if m.nkey else mujoco.mj_resetData(m, d)
    rng = np.random.default_rng(0)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    steps_per_ctrl = max(1, int(0.1 / m.opt.timestep))
    for k in range(int(2.0 / m.opt.timestep)):
        if k % steps_per_ctrl == 0:
            d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))
    assert [int(w.number) for w in d.warning] == [0] * len(d.warning)
