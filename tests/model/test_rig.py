"""The rig model reads the MJCF's conventions; a second, different rig loads unchanged."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robodress.errors import ModelError, UnknownNameError
from robodress.model import MujocoKinematics, build_casadi_kinematics, load_rig
from robodress.model.rig import rig_from_mjmodel

FIVE_DOF_ARM = """
<mujoco model="five_dof">
  <size nuser_jnt="2"/>
  <custom><numeric name="control_rate_hz" data="100"/></custom>
  <worldbody>
    <body name="base" pos="0 0 0.1">
      <geom type="sphere" size="0.06" group="3"/>
      <body name="link1" pos="0 0 0.05">
        <joint name="j1" axis="0 0 1" range="-3 3" user="2 10"/>
        <geom type="cylinder" size="0.03 0.02" group="2"/>
        <body name="link2" pos="0 0 0.05">
          <joint name="j2" axis="0 1 0" range="-1.5 1.5" user="2 10"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.03" group="1"/>
          <geom type="sphere" pos="0.05 0 0" size="0.03" group="3"/>
          <geom type="sphere" pos="0.15 0 0" size="0.03" group="3"/>
          <body name="link3" pos="0.2 0 0">
            <joint name="j3" axis="0 1 0" range="-2 2" user="3 12"/>
            <geom type="sphere" pos="0.08 0 0" size="0.03" group="3"/>
            <body name="link4" pos="0.16 0 0">
              <joint name="j4" axis="0 1 0" range="-2 2" user="3 12"/>
              <joint name="j5" axis="1 0 0" range="-3 3" user="4 20"/>
              <geom type="sphere" pos="0.04 0 0" size="0.025" group="3"/>
              <site name="tool" pos="0.08 0 0" group="4"/>
              <site name="tool_tip" pos="0.12 0 0" group="4"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_reference_rig_reads_joints_effectors_and_limits(rig):
    assert rig.nq == 13
    assert rig.joint_names[:2] == ["l_shoulder_pitch", "l_shoulder_roll"]
    assert rig.effector("r_hand").parent_joint == "r_wrist_roll"
    assert rig.effector("r_hand").tip_site == "r_hand_tip"
    assert rig.effector("l_clamp").gripper_joint == rig.joint_index("l_clamp")
    assert list(rig.effector("r_hand").chain) == list(range(7, 13))
    assert rig.joints[rig.joint_index("r_elbow")].servo == "XM430-W350"
    assert np.all(rig.q_min < rig.q_max) and np.all(rig.v_max > 0) and np.all(rig.a_max > 0)
    assert rig.control_rate_hz == 50
    assert 6 not in rig.arm_joint_indices


def test_sphere_pairs_exclude_same_and_adjacent_bodies(rig):
    m = rig.mj_model
    body = rig.spheres.body_ids
    for i, j in rig.spheres.pairs:
        bi, bj = int(body[i]), int(body[j])
        assert bi != bj
        assert m.body_parentid[bi] != bj and m.body_parentid[bj] != bi
    names = {(m.body(body[i]).name, m.body(body[j]).name) for i, j in rig.spheres.pairs}
    # The hand and the torso merely touch at some poses; the pair stays.
    assert ("torso", "r_hand") in names
    # The torso and the upper arm are separated by a shoulder link, so they are checked.
    assert ("torso", "r_upper_arm") in names


def test_home_is_collision_free(rig):
    assert MujocoKinematics(rig).min_sphere_clearance(rig.home) > 0


def test_a_second_rig_loads_with_no_code_change():
    m = mujoco.MjModel.from_xml_string(FIVE_DOF_ARM)
    arm = rig_from_mjmodel(m, "five_dof.xml")
    assert arm.nq == 5 and arm.control_rate_hz == 100
    assert arm.effector("tool").chain == (0, 1, 2, 3, 4)
    assert arm.effector("tool").parent_joint == "j5"
    assert len(arm.spheres.radii) == 5 and len(arm.spheres.pairs) > 0
    kin = MujocoKinematics(arm)
    cfk = build_casadi_kinematics(arm)
    rng = np.random.default_rng(3)
    for _ in range(100):
        q = arm.random_configuration(rng)
        p, _ = cfk.site_function("tool")(q)
        np.testing.assert_allclose(
            np.asarray(p).ravel(), kin.site_pose(q, "tool").p_world, atol=1e-9
        )


def test_unknown_names_list_the_choices(rig):
    with pytest.raises(UnknownNameError, match="Available"):
        rig.effector("left_foot")
    with pytest.raises(UnknownNameError, match="r_elbow"):
        rig.joint_index("elbow")


def test_missing_and_broken_files_name_the_file(tmp_path):
    with pytest.raises(ModelError, match="no such rig file"):
        load_rig(tmp_path / "nope.xml")
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ModelError, match="broken.xml"):
        load_rig(broken)


def test_a_joint_without_speed_limits_is_refused():
    xml = FIVE_DOF_ARM.replace('user="2 10"', 'user="0 10"', 1)
    with pytest.raises(ModelError, match=r"joint\[j1\].user"):
        rig_from_mjmodel(mujoco.MjModel.from_xml_string(xml), "five_dof.xml")
