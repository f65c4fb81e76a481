"""Drag and stretch keyframes through the real collision-free IK, then planned legs."""

import numpy as np
import pytest
from plan_helpers import dense, mujoco_min_distance

from robodress.errors import IKError, PlanningError
from robodress.ik import IKRequest, IKSolver, IKTerms
from robodress.model import MujocoKinematics
from robodress.planning import ObstacleSpheres
from robodress.planning.keyframes import (
    drag_nodes,
    plan_through_keyframes,
    solve_keyframes,
    stretch_targets,
)

# A mannequin arm in front of the rig: wrist, elbow, shoulder, and its radii there.
LIMB = np.array([[0.36, -0.32, 0.95], [0.36, -0.08, 0.98], [0.33, 0.12, 1.05]])
RADII = np.array([0.03, 0.04, 0.05])


def limb_spheres():
    centers, radii = [LIMB[0]], [RADII[0]]
    for a, b, ra, rb in zip(LIMB[:-1], LIMB[1:], RADII[:-1], RADII[1:]):
        for t in np.linspace(0, 1, 5)[1:]:
            centers.append(a + t * (b - a))
            radii.append(ra + t * (rb - ra))
    return ObstacleSpheres(np.array(centers), np.array(radii))


@pytest.fixture(scope="module")
def ik(rig):
    obstacles = limb_spheres()
    solver = IKSolver(rig, ["r_hand"], terms=IKTerms(max_obstacles=len(obstacles.radii)))
    rows = np.column_stack([obstacles.centers, obstacles.radii])

    def solve(target, q_seed):
        res = solver.solve(
            IKRequest(targets=target, q_n=q_seed, box=None, obstacles=rows, q_init=q_seed)
        )
        if not res.reached:
            raise IKError(f"keyframe missed by {res.residual:.3f} m")
        return res.q

    return solve, obstacles


def test_drag_nodes_sit_just_off_the_limb():
    nodes = drag_nodes(LIMB, RADII, np.array([0.0, 0.0, 1.0]), clearance=0.05)
    off = nodes - LIMB
    np.testing.assert_allclose(np.linalg.norm(off, axis=1), RADII + 0.05)
    assert (off[:, 2] > 0).all()  # on the requested side
    axis = np.gradient(LIMB, axis=0)
    np.testing.assert_allclose(np.einsum("ij,ij->i", off, axis), 0.0, atol=1e-12)
    with pytest.raises(PlanningError):
        drag_nodes(LIMB, RADII, LIMB[1] - LIMB[0], 0.05)  # side along the limb


def test_stretch_targets_run_along_anchor_to_effector():
    anchor, eff = np.array([0.0, 0.18, 1.25]), np.array([0.2, 0.3, 1.0])
    t = stretch_targets(anchor, eff, distance=0.1, spacing=0.03)
    assert len(t) == 4
    d = (eff - anchor) / np.linalg.norm(eff - anchor)
    np.testing.assert_allclose(t[-1], eff + 0.1 * d)
    np.testing.assert_allclose(np.cross(t - eff, d), 0.0, atol=1e-12)
    assert (np.linalg.norm(np.diff(np.vstack([eff, t]), axis=0), axis=1) <= 0.03 + 1e-12).all()


def test_drag_keyframes_reach_nodes_and_the_path_is_free(rig, ik):
    solve, obstacles = ik
    nodes = drag_nodes(LIMB, RADII, np.array([0.0, 0.0, 1.0]), clearance=0.06)
    keys = solve_keyframes(nodes, rig.home, solve)
    kin = MujocoKinematics(rig)
    for k, n in zip(keys, nodes):
        assert np.linalg.norm(kin.site_pose(k, "r_hand").p_world - n) < 1e-3
    joints = np.array(rig.effector("r_hand").chain)
    path = plan_through_keyframes(rig, rig.home, keys, joints, np.random.default_rng(0), obstacles)
    assert np.array_equal(path.q[0], rig.home)
    for k in keys:  # passes through every keyframe (arm joints)
        assert np.min(np.abs(path.q[:, joints] - k[joints]).max(axis=1)) < 1e-12
    assert mujoco_min_distance(rig, dense(path.q), obstacles).min() >= -1e-4
    assert path.info["keyframes"] == 3


def test_unreachable_keyframe_raises(rig, ik):
    solve, _ = ik
    with pytest.raises(IKError):
        solve_keyframes(np.array([[2.0, 0.0, 1.0]]), rig.home, solve)


def test_drag_legs_timed_with_checked_ticks(rig, ik):
    from robodress.planning import make_chord_check, time_parameterize
    from robodress.safety import CommandFilter, JointLimits

    solve, obstacles = ik
    keys = solve_keyframes(
        drag_nodes(LIMB, RADII, np.array([0.0, 0.0, 1.0]), 0.06), rig.home, solve
    )
    joints = np.array(rig.effector("r_hand").chain)
    path = plan_through_keyframes(rig, rig.home, keys, joints, np.random.default_rng(1), obstacles)
    check = make_chord_check(rig, rig.home, joints, obstacles)
    limits = JointLimits.from_rig(rig)
    traj = time_parameterize(path, limits, rig.control_dt, chord_check=check)
    assert check(traj.q[:-1], traj.q[1:]).all()
    f = CommandFilter(limits, rig.control_dt)
    f.reset(traj.q[0])
    assert not any(f.apply(q).clipped.any() for q in traj.q[1:])


def test_stretch_with_explicit_direction():
    t = stretch_targets(np.zeros(3), np.array([0.0, 0.0, -0.3]), 0.1, 0.05, np.array([1.0, 0, 0]))
    np.testing.assert_allclose(t[-1], [0.1, 0.0, -0.3])
    with pytest.raises(PlanningError):
        stretch_targets(np.zeros(3), np.zeros(3), 0.1, 0.05)
