"""The batched sphere FK and checker agree with MuJoCo; the lever bounds hold."""

import mujoco
import numpy as np
import pytest

from robodress.errors import PlanningError
from robodress.model import MujocoKinematics
from robodress.planning.collision import ObstacleSpheres, SphereChecker
from robodress.planning.fk_batch import BatchSphereFK


@pytest.mark.parametrize("joints", [None, np.arange(6), np.array([3, 4, 9, 12])])
def test_batch_fk_matches_mujoco(rig, joints):
    joints = rig.arm_joint_indices if joints is None else joints
    rng = np.random.default_rng(0)
    kin = MujocoKinematics(rig)
    hold = rig.random_configuration(rng)
    fk = BatchSphereFK(rig, joints, hold)
    Q = rng.uniform(rig.q_min[joints], rig.q_max[joints], size=(25, len(joints)))
    centers = fk.centers(Q)
    for q, c in zip(Q, centers):
        full = hold.copy()
        full[joints] = q
        np.testing.assert_allclose(c, kin.sphere_centers(full), atol=1e-12)


def test_clearance_matches_mujoco_geom_distance(rig):
    rng = np.random.default_rng(1)
    checker = SphereChecker(rig, rig.arm_joint_indices, rig.home)
    m = rig.mj_model
    d = mujoco.MjData(m)
    g = rig.spheres.geom_ids
    for _ in range(5):
        q = rng.uniform(checker.lower, checker.upper)
        d.qpos[:] = checker.full(q)[0]
        mujoco.mj_kinematics(m, d)
        ref = [
            mujoco.mj_geomDistance(m, d, int(g[i]), int(g[j]), 10.0, None) for i, j in checker.pairs
        ]
        np.testing.assert_allclose(checker.clearances(q)[0], ref, atol=1e-9)


@pytest.mark.parametrize("joints", [None, np.arange(6)])
def test_rate_bound_holds(rig, joints):
    """|c(q + dq) - c(q)| <= weights @ |dq| for every pair, over random small moves."""
    joints = rig.arm_joint_indices if joints is None else joints
    rng = np.random.default_rng(2)
    obstacles = ObstacleSpheres(
        np.array([[0.3, 0.0, 1.0], [0.3, 0.1, 0.9]]), np.array([0.05, 0.04])
    )
    checker = SphereChecker(rig, joints, rig.home, obstacles)
    Q = rng.uniform(checker.lower, checker.upper, size=(400, checker.dim))
    dQ = rng.normal(size=Q.shape) * rng.choice([0.002, 0.05, 0.3], size=(len(Q), 1))
    change = np.abs(checker.clearances(Q + dQ) - checker.clearances(Q))
    bound = np.abs(dQ) @ checker.weights.T
    assert (change <= bound + 1e-12).all()
    assert (checker.weights > 0).any(axis=1).all()  # every checked pair can move


def test_obstacles_and_held_joints(rig):
    hand = MujocoKinematics(rig).site_pose(rig.home, "l_clamp").p_world
    on_hand = ObstacleSpheres(hand[None], np.array([0.02]))
    checker = SphereChecker(rig, np.arange(6), rig.home, on_hand)
    assert not checker.valid(rig.home[:6])
    assert SphereChecker(rig, np.arange(6), rig.home).valid(rig.home[:6])
    # The right arm is held: its pairs with the torso are constant, not re-evaluated.
    assert checker.fixed_clearance > 0
    assert len(checker.pairs) < len(rig.spheres.pairs) + len(checker.fk.moving)
    with pytest.raises(PlanningError):
        ObstacleSpheres(np.zeros((2, 3)), np.array([0.1]))


def test_certified_edges_pass_a_dense_recheck(rig):
    from plan_helpers import dense

    from robodress.planning.motion import MotionChecker

    rng = np.random.default_rng(4)
    checker = SphereChecker(rig, rig.arm_joint_indices, rig.home)
    motion = MotionChecker(checker)
    A = rng.uniform(checker.lower, checker.upper, size=(1500, checker.dim))
    B = np.clip(A + rng.normal(size=A.shape) * 2.0, checker.lower, checker.upper)
    keep = checker.is_valid(A) & checker.is_valid(B)
    A, B = A[keep], B[keep]
    ok = motion.segments_valid(A, B)
    assert 0.05 < ok.mean() < 0.995  # both outcomes occur
    for a, b in zip(A[ok], B[ok]):
        assert checker.is_valid(dense(np.stack([a, b]), 0.005)).all()
    # Rejected edges really collide (at the 1e-3 rad resolution) in nearly every case.
    hits = [
        not checker.is_valid(dense(np.stack([a, b]), 0.001)).all() for a, b in zip(A[~ok], B[~ok])
    ]
    assert np.mean(hits) > 0.9


TILTED = """
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <size nuser_jnt="2"/>
  <worldbody>
    <geom type="sphere" group="3" pos="0 0 0" size="0.1" contype="2" conaffinity="2"/>
    <body name="a" pos="0 0 0.3" quat="0.9 0.1 0.3 0.2">
      <joint name="j0" axis="1 1 0" range="-2 2" user="1 5"/>
      <joint name="j1" axis="0 0.6 0.8" pos="0.05 0 0" range="-2 2" user="1 5"/>
      <geom type="sphere" group="3" pos="0.2 0.05 0" size="0.04" contype="2" conaffinity="2"/>
      <body name="b" pos="0.3 0 0">
        <joint name="j2" axis="0.3 -0.5 0.8" range="-2 2" user="1 5"/>
        <geom type="sphere" group="3" pos="0.1 0.1 -0.05" size="0.03" contype="2" conaffinity="2"/>
        <body name="c" pos="0.2 0 0">
          <joint name="j3" axis="0 0 1" range="-2 2" user="1 5"/>
          <geom type="sphere" group="3" pos="0.1 0 0" size="0.03" contype="2" conaffinity="2"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_general_axes_fk_and_rate_bound():
    """Tilted hinge axes and body rotations (the Rodrigues path), checked against MuJoCo."""
    import mujoco

    from robodress.model.rig import rig_from_mjmodel

    rig = rig_from_mjmodel(mujoco.MjModel.from_xml_string(TILTED))
    kin = MujocoKinematics(rig)
    rng = np.random.default_rng(5)
    for joints in (np.arange(4), np.array([1, 3])):
        hold = rig.random_configuration(rng)
        checker = SphereChecker(rig, joints, hold)
        assert len(checker.pairs) >= 2
        Q = rng.uniform(checker.lower, checker.upper, size=(50, len(joints)))
        for q, c in zip(Q, checker.fk.centers(Q)):
            np.testing.assert_allclose(c, kin.sphere_centers(checker.full(q)[0]), atol=1e-12)
        dQ = rng.normal(size=Q.shape) * 0.1
        change = np.abs(checker.clearances(Q + dQ) - checker.clearances(Q))
        assert (change <= np.abs(dQ) @ checker.weights.T + 1e-12).all()
