"""The seed's extra terms: orientation, stretch with an anchor node, obstacles, two effectors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robodress.ik import IKRequest, IKSolver, IKTerms
from robodress.model import MujocoKinematics, RigModel
from robodress.safety import CommandFilter, JointLimits

from .helpers import RIGHT_ARM, active_clearance, free_pose, tick_box

PROPERTY = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
seeds = st.integers(min_value=0, max_value=2**31 - 1)
LEFT_ARM = list(range(6))


def hand_axis(kin: MujocoKinematics, q: np.ndarray) -> np.ndarray:
    r = kin.site_pose(q, "r_hand_tip").p_world - kin.site_pose(q, "r_hand").p_world
    return r / np.linalg.norm(r)


@PROPERTY
@given(seed=seeds)
def test_orientation_term_never_turns_the_axis_away_from_d(rig, kin, tick_solver, seed):
    rng = np.random.default_rng(seed)
    q_n = free_pose(rig, kin, rng)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    p_n = kin.site_pose(q_n, "r_hand").p_world
    res = tick_solver.solve(IKRequest(targets=p_n, q_n=q_n, box=tick_box(rig, q_n), direction=d))
    assert res.reached
    assert d @ hand_axis(kin, res.q) >= d @ hand_axis(kin, q_n) - 1e-6


@pytest.mark.parametrize("d", [(0.0, 0.0, -1.0), (-0.1, -0.8, -0.6), (-0.3, -0.5, -0.8)])
def test_alignment_turns_the_axis_toward_d_and_is_never_clipped(rig, kin, tick_solver, d):
    """The controller's loop: the box from the command filter, the answer sent through it."""
    d = np.asarray(d) / np.linalg.norm(d)
    plain = IKSolver(rig, ["r_hand"], RIGHT_ARM, IKTerms(joint_weight=0.1))
    best = []
    for solver in (tick_solver, plain):
        filt = CommandFilter(JointLimits.from_rig(rig), rig.control_dt)
        filt.reset(rig.home)
        q = rig.home.copy()
        alignment = []
        for _ in range(100):  # two seconds of alignment, 2 mm per tick along d
            p = kin.site_pose(q, "r_hand").p_world + 0.002 * d
            req = IKRequest(targets=p, q_n=q, q_ref=rig.home, box=filt.box(), direction=d)
            res = solver.solve(req)
            sent = filt.apply(res.q)
            assert not sent.clipped.any(), sent.reasons
            q = sent.q
            assert res.residual < 2e-3  # the hand keeps up (the first ticks accelerate)
            alignment.append(d @ hand_axis(kin, q))
        best.append(max(alignment))
    assert d @ hand_axis(kin, rig.home) < 0.0
    assert best[0] > 0.9
    assert best[0] > best[1] + 0.2


@pytest.fixture(scope="module")
def stretch_solver(rig: RigModel) -> IKSolver:
    terms = IKTerms(joint_weight=0.1, stretch_weight=10.0, anchor_site="l_clamp")
    return IKSolver(rig, ["r_hand"], LEFT_ARM + RIGHT_ARM, terms)


@PROPERTY
@given(seed=seeds)
def test_anchor_stays_within_half_a_millimetre_while_the_arm_stretches(
    rig, kin, stretch_solver, seed
):
    rng = np.random.default_rng(seed)
    q_n = free_pose(rig, kin, rng)
    while stretch_solver.checker.clearances(q_n, None).min() < 0.005:  # both arms clear
        q_n = free_pose(rig, kin, rng)
    anchor = kin.site_pose(q_n, "l_clamp").p_world
    hand = kin.site_pose(q_n, "r_hand").p_world
    d_s = (hand - anchor) / np.linalg.norm(hand - anchor)
    # The reference pulls the whole body elsewhere: only the anchor term keeps the clamp.
    q_ref = rig.random_configuration(rng)
    res = stretch_solver.solve(IKRequest(targets=hand + 0.05 * d_s, q_n=q_n, q_ref=q_ref))
    assert np.linalg.norm(kin.site_pose(res.q, "l_clamp").p_world - anchor) <= 5e-4
    assert active_clearance(rig, kin, res.q) >= -1e-4
    assert np.all(res.q >= rig.q_min - 1e-6) and np.all(res.q <= rig.q_max + 1e-6)


def test_stretch_term_lines_the_limb_up_with_the_stretch_direction(rig, kin, stretch_solver):
    q_n = rig.home.copy()
    anchor = kin.site_pose(q_n, "l_clamp").p_world
    d_s = np.array([0.3, -1.0, 0.0]) / np.linalg.norm([0.3, -1.0, 0.0])
    target = kin.site_pose(q_n, "r_hand").p_world + 0.15 * d_s
    res = stretch_solver.solve(IKRequest(targets=target, q_n=q_n, stretch_direction=d_s))
    assert res.reached, res.reason
    plain_terms = IKTerms(joint_weight=0.1, anchor_site="l_clamp")
    plain = IKSolver(rig, ["r_hand"], LEFT_ARM + RIGHT_ARM, plain_terms)
    ref = plain.solve(IKRequest(targets=target, q_n=q_n))

    def alignment(q: np.ndarray) -> float:  # mean d_s^T r_i over the limb's capsule axes
        axes = []
        for body in ("r_upper_arm", "r_forearm", "r_hand"):
            R = kin.body_pose(q, body).R_world_site
            axes.append(R @ np.array([0.0, 0.0, -1.0]))
        return float(np.mean([d_s @ a for a in axes]))

    assert alignment(res.q) > alignment(ref.q) + 0.05
    elbow = rig.joint_index("r_elbow")
    assert res.q[elbow] < ref.q[elbow] - 0.2  # the limb straightens into the sleeve
    assert np.linalg.norm(kin.site_pose(res.q, "l_clamp").p_world - anchor) <= 5e-4


def test_obstacle_spheres_keep_the_arm_out(rig, kin, tick_solver):
    q_n = rig.home.copy()
    p_n = kin.site_pose(q_n, "r_hand").p_world
    d = np.array([0.0, 0.0, -1.0])
    obstacle = np.array([[*(p_n + np.array([0.0, 0.0, -0.06])), 0.02]])  # just below the hand
    q = q_n
    for _ in range(30):
        p = kin.site_pose(q, "r_hand").p_world + 0.004 * d
        res = tick_solver.solve(
            IKRequest(targets=p, q_n=q, box=tick_box(rig, q), direction=d, obstacles=obstacle)
        )
        q = res.q
        clear = tick_solver.checker.clearances(q, obstacle)
        assert clear.min() >= -1e-4
    assert not res.reached  # blocked by the obstacle


def test_two_effectors_reach_their_targets_together(rig, kin):
    solver = IKSolver(rig, ["r_hand", "l_clamp"])
    assert set(solver.active) == set(LEFT_ARM + RIGHT_ARM)
    rng = np.random.default_rng(3)
    done = 0
    while done < 10:
        q_n, q_true = free_pose(rig, kin, rng), free_pose(rig, kin, rng)
        if min(solver.checker.clearances(q, None).min() for q in (q_n, q_true)) < 0.005:
            continue  # the left arm must be clear too
        done += 1
        targets = np.array([kin.site_pose(q_true, s).p_world for s in ("r_hand", "l_clamp")])
        res = solver.solve(IKRequest(targets=targets, q_n=q_n))
        assert res.reached, res.reason
        for s, t in zip(("r_hand", "l_clamp"), targets):
            assert np.linalg.norm(kin.site_pose(res.q, s).p_world - t) <= 1e-4
