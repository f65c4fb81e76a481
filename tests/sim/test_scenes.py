"""Every twin scene compiles, settles and steps with random in-range controls, warning-free."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robodress.hal.sim import SceneParams, build_scene
from robodress.hal.sim.health import warning_counts
from robodress.hal.sim.mjcf import CLOTH_CONTYPE, FLEX_NAME


@pytest.mark.parametrize("name", ["sleeve_scene", "assist_scene"])
def test_scene_steps_with_random_controls_without_warnings(name, request, rig):
    scene = request.getfixturevalue(name)
    m = scene.model
    d = scene.make_data()
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_CG
    assert m.opt.timestep <= 0.004
    rng = np.random.default_rng(1)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    for k in range(int(1.0 / m.opt.timestep)):
        if k % 50 == 0:
            d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))
    assert warning_counts(d).tolist() == [0] * mujoco.mjtWarning.mjNWARNING.value


def test_sleeve_hangs_from_the_clamp_with_the_garment_order_kept(sleeve_scene):
    s = sleeve_scene
    d = s.make_data()
    v = s.vertices(d)
    assert v.shape == (s.garment.n_vertices, 3)
    np.testing.assert_allclose(v, d.flexvert_xpos, atol=1e-9)
    # hanging: the cuff is well below the armhole, the armhole near the clamp
    arm = v[s.garment.feature("armhole").loop]
    cuff = v[s.garment.feature("cuff").loop]
    assert cuff[:, 2].mean() < arm[:, 2].mean() - 0.3
    clamp = d.site("l_clamp").xpos
    held = v[s.grip_vertices[("l_clamp", "armhole")]]
    assert np.linalg.norm(held.mean(axis=0) - clamp) < 0.05
    # the settled cloth is at rest
    assert np.abs(d.qvel[s.vertex_dofs]).max() < 1e-9


def test_the_flex_touches_the_rig_capsules_and_not_itself(sleeve_scene):
    m = sleeve_scene.model
    f = sleeve_scene.flex_id
    assert m.flex_contype[f] == CLOTH_CONTYPE and m.flex_conaffinity[f] == 0
    collision = m.geom_group == 1
    assert np.all(m.geom_conaffinity[collision] & CLOTH_CONTYPE)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, FLEX_NAME) == f
    assert m.flex_edgeequality[f]


def test_grip_arc_follows_the_pad(sleeve_scene):
    s = sleeve_scene
    d = s.make_data()
    held = s.vertices(d)[s.grip_vertices[("l_clamp", "armhole")]]
    R = d.site("l_clamp").xmat.reshape(3, 3)
    chord = held[-1] - held[0]
    # the 120-degree arc's chord (about 10 cm) runs along the pad (the clamp's y axis)
    assert 0.08 < np.linalg.norm(chord) < 0.12
    assert abs(chord @ R[:, 1]) / np.linalg.norm(chord) > 0.95


def test_assist_exposes_the_mannequin_arm(assist_scene):
    pts = assist_scene.body_points
    assert set(pts) >= {"wrist", "elbow", "shoulder"}
    arm = np.linalg.norm(pts["wrist"] - pts["elbow"])
    arm += np.linalg.norm(pts["elbow"] - pts["shoulder"])
    assert arm == pytest.approx(0.6)
    names = [c.name for c in assist_scene.body_capsules]
    assert {"upper_arm", "forearm", "hand"} <= set(names)
    m = assist_scene.model
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "body:forearm")
    assert g >= 0 and m.geom_conaffinity[g] & CLOTH_CONTYPE
    # the sleeve starts over the fist, its armhole around the wrist
    d = assist_scene.make_data()
    rim = assist_scene.vertices(d)[assist_scene.garment.feature("armhole").loop].mean(axis=0)
    assert np.linalg.norm(rim - pts["wrist"]) < 0.08


def test_settled_state_is_cached_on_disk(tmp_path, monkeypatch, rig):
    monkeypatch.setenv("ROBODRESS_CACHE", str(tmp_path))
    from robodress.hal.sim import settle

    params = SceneParams(n_vertices=80, settle_time=0.3, friction=0.41)
    first = build_scene(params, rig=rig)
    files = list((tmp_path / "sim").glob("settle-*.npy"))
    assert len(files) == 1
    settle._MEMORY.clear()
    second = build_scene(params, rig=rig)
    np.testing.assert_array_equal(first.settled, second.settled)
    other = build_scene(params.replace(friction=0.3), rig=rig)
    assert len(list((tmp_path / "sim").glob("settle-*.npy"))) == 2
    assert other.settled.shape == first.settled.shape


def test_self_collision_option_compiles_and_steps_cleanly(rig):
    scene = build_scene(SceneParams(n_vertices=120, settle_time=0.3, self_collision=True), rig=rig)
    m = scene.model
    assert m.flex_contype[scene.flex_id] & m.flex_conaffinity[scene.flex_id]
    assert m.flex_selfcollide[scene.flex_id] != mujoco.mjtFlexSelf.mjFLEXSELF_NONE
    d = scene.make_data()
    for _ in range(100):
        mujoco.mj_step(m, d)
    assert warning_counts(d).sum() == 0 and np.all(np.isfinite(d.qpos))
