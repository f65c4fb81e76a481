"""The generated CasADi FK agrees with MuJoCo; Jacobians agree with finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.model import MujocoKinematics, build_casadi_kinematics


@pytest.fixture(scope="module")
def kin(rig):
    return MujocoKinematics(rig)


@pytest.fixture(scope="module")
def cfk(rig):
    return build_casadi_kinematics(rig)


def test_casadi_fk_matches_mujoco_on_1000_configurations(rig, kin, cfk):
    rng = np.random.default_rng(0)
    fns = {e: cfk.site_function(e) for e in rig.effectors}
    worst = 0.0
    for _ in range(1000):
        q = rig.random_configuration(rng)
        for name, fn in fns.items():
            p, R = fn(q)
            ref = kin.site_pose(q, name)
            worst = max(worst, np.abs(np.asarray(p).ravel() - ref.p_world).max())
            worst = max(worst, np.abs(np.asarray(R) - ref.R_world_site).max())
        centers = np.asarray(cfk.sphere_centers(q))
        worst = max(worst, np.abs(centers - kin.sphere_centers(q)).max())
    assert worst < 1e-9


def test_mujoco_jacobian_matches_finite_differences(rig, kin):
    rng = np.random.default_rng(1)
    eps = 1e-6
    for _ in range(20):
        q = rig.random_configuration(rng)
        jacp, _ = kin.site_jacobian(q, "r_hand")
        fd = np.zeros_like(jacp)
        for i in range(rig.nq):
            dq = np.zeros(rig.nq)
            dq[i] = eps
            fd[:, i] = (
                kin.site_pose(q + dq, "r_hand").p_world - kin.site_pose(q - dq, "r_hand").p_world
            ) / (2 * eps)
        np.testing.assert_allclose(jacp, fd, atol=1e-7)


def test_casadi_jacobian_matches_mujoco(rig, kin, cfk):
    rng = np.random.default_rng(2)
    jac = cfk.site_jacobian_function("l_clamp")
    for _ in range(20):
        q = rig.random_configuration(rng)
        np.testing.assert_allclose(
            np.asarray(jac(q)), kin.site_jacobian(q, "l_clamp")[0], atol=1e-9
        )
