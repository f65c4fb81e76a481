"""The CasADi problem: its values agree with MuJoCo, its derivatives with finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.ik import IKRequest, IKSolver, IKTerms
from robodress.model import MujocoKinematics, RigModel

from .helpers import RIGHT_ARM

LEFT_ARM = list(range(6))
W = np.linspace(0.5, 2.0, 12)


@pytest.fixture(scope="module")
def full(rig: RigModel) -> IKSolver:
    """Every term on: orientation, stretch, anchor, two obstacle slots, both arms active."""
    terms = IKTerms(
        joint_weight=tuple(W), position_weight=1e3, orientation_weight=2.0, stretch_weight=3.0,
        anchor_site="l_clamp", max_obstacles=2,
    )  # fmt: skip
    return IKSolver(rig, ["r_hand"], LEFT_ARM + RIGHT_ARM, terms)


def _loaded(full: IKSolver, rng: np.random.Generator):  # noqa: ANN202
    rig = full.rig
    q_n = rig.random_configuration(rng)
    req = IKRequest(
        targets=rng.uniform([-0.2, -0.6, 0.8], [0.5, 0.0, 1.5]),
        q_n=q_n,
        q_ref=rig.random_configuration(rng),
        direction=rng.normal(size=3),
        stretch_direction=rng.normal(size=3),
        anchor_position=rng.uniform(-0.5, 0.5, 3) + [0, 0, 1.2],
        obstacles=np.array([[0.3, -0.3, 1.0, 0.05], [0.2, 0.1, 1.3, 0.04]]),
    )
    full.nlp_arguments(req)  # packs the parameters into the evaluators
    return full._lins[0], req


def test_values_agree_with_mujoco(rig, full):
    kin = MujocoKinematics(rig)
    rng = np.random.default_rng(0)
    lay = full.problem.layout
    for _ in range(5):
        lin, req = _loaded(full, rng)
        x = rig.random_configuration(rng)[full.active]
        lin.x[:] = x
        lin.evaluate()
        q = full.full_pose(x, req)
        P = lin.P
        d = P[lay.direction]
        d_s = P[lay.stretch]
        hand = kin.site_pose(q, "r_hand").p_world
        axis = (kin.site_pose(q, "r_hand_tip").p_world - hand) / 0.065
        limb = [
            kin.body_pose(q, b).R_world_site @ [0.0, 0.0, -1.0]
            for b in ("r_upper_arm", "r_forearm", "r_hand")
        ]
        r = x - P[lay.x_ref]
        expected = (
            W @ (r * r)
            + 1e3 * np.sum((hand - req.targets) ** 2)
            + 2.0 * (1 - d @ axis)
            + 3.0 * sum(1 - d_s @ a for a in limb)
        )
        assert lin.out["cost"][0] == pytest.approx(expected, rel=1e-9)
        np.testing.assert_allclose(
            lin.out["errors"], [np.linalg.norm(hand - req.targets)], atol=1e-12
        )
        anchor = kin.site_pose(q, "l_clamp").p_world - req.anchor_position
        np.testing.assert_allclose(lin.out["anchor"], anchor, atol=1e-12)
        np.testing.assert_allclose(
            lin.out["gap"], full.checker.clearances(q, req.obstacles), atol=1e-9
        )


@pytest.mark.parametrize(
    ("value", "jacobian"), [("gap", "J_gap"), ("anchor", "J_anchor"), ("eq", "J_eq")]
)
def test_jacobians_match_finite_differences(rig, full, value, jacobian):
    rng = np.random.default_rng(1)
    lin, _ = _loaded(full, rng)
    x = rig.random_configuration(rng)[full.active]
    lin.x[:] = x
    lin.evaluate()
    J = lin.out[jacobian].copy()
    h = 1e-6
    fd = np.zeros_like(J)
    for k in range(len(x)):
        for sign in (1, -1):
            lin.x[:] = x
            lin.x[k] += sign * h
            lin.evaluate()
            fd[:, k] += sign * lin.out[value] / (2 * h)
    np.testing.assert_allclose(J, fd, atol=1e-6)


def test_gradient_matches_finite_differences_and_hessian_is_gauss_newton(rig, full):
    rng = np.random.default_rng(2)
    lin, _ = _loaded(full, rng)
    x = rig.random_configuration(rng)[full.active]
    lin.x[:] = x
    lin.evaluate()
    grad, hess = lin.out["grad"].copy(), lin.out["hess"].copy()
    h = 1e-6
    fd = np.zeros_like(grad)
    for k in range(len(x)):
        for sign in (1, -1):
            lin.x[:] = x
            lin.x[k] += sign * h
            lin.evaluate()
            fd[k] += sign * lin.out["cost"][0] / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(hess, hess.T, atol=1e-9)
    assert np.linalg.eigvalsh(hess).min() >= 2 * W.min() - 1e-6  # 2W + sum J^T J: positive definite


def test_the_graph_is_built_once(rig, full):
    f = full.problem.function
    rng = np.random.default_rng(3)
    for _ in range(3):
        full.solve(_loaded(full, rng)[1])
    assert full.problem.function is f


@pytest.mark.slow
def test_jit_compiled_function_matches_the_interpreted_one(rig):
    from robodress.ik import IKSettings

    terms = IKTerms(orientation_weight=1.0)
    plain = IKSolver(rig, ["r_hand"], RIGHT_ARM, terms)
    compiled = IKSolver(rig, ["r_hand"], RIGHT_ARM, terms, IKSettings(jit=True))
    rng = np.random.default_rng(4)
    for _ in range(3):
        req = IKRequest(
            targets=[0.3, -0.3, 1.0], q_n=rig.random_configuration(rng), direction=[0, 0, -1]
        )
        for s in (plain, compiled):
            s.nlp_arguments(req)
            s._lins[0].x[:] = req.q_n[RIGHT_ARM]
            s._lins[0].evaluate()
        for key in ("cost", "grad", "hess", "gap", "J_gap"):
            np.testing.assert_allclose(
                compiled._lins[0].out[key], plain._lins[0].out[key], rtol=1e-12, atol=1e-12
            )
