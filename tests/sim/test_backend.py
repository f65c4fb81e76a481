"""The twin's backend: Dynamixel-like position control, grip and release, divergence."""

from __future__ import annotations

import time

import numpy as np
import pytest

from robodress.errors import SimulationError, UnknownNameError
from robodress.hal.sim import SimBackend

HELD = ("l_clamp", "armhole")


def _grip_error(backend: SimBackend, key=HELD) -> float:
    s, d = backend.scene, backend.data
    ids = s.grip_eq_ids[key]
    bid = s.body_id(s.grips[key].body)
    R, p = d.xmat[bid].reshape(3, 3), d.xpos[bid]
    anchors = backend.model.eq_data[ids, 3:6] @ R.T + p
    return float(np.linalg.norm(s.vertices(d)[s.grips[key].vertices] - anchors, axis=1).max())


def test_the_held_feature_follows_the_clamp_within_5_mm(sleeve_scene, rig):
    with SimBackend(sleeve_scene) as robot:
        assert robot.gripped == {"l_clamp": "armhole"}
        q0 = robot.read_state().q
        target = q0.copy()
        target[rig.joint_index("l_shoulder_pitch")] -= 0.3
        target[rig.joint_index("l_elbow")] += 0.3
        moved_from = robot.cloth_observation().vertices[sleeve_scene.grips[HELD].vertices]
        worst = 0.0
        for _ in range(40):
            robot.send_positions(target)
            robot.wait_for_tick()
            worst = max(worst, _grip_error(robot))
        held = robot.cloth_observation().vertices[sleeve_scene.grips[HELD].vertices]
        assert np.linalg.norm(held - moved_from, axis=1).min() > 0.05  # the clamp really moved
        assert worst < 0.005


def test_release_lets_the_sleeve_fall_and_grip_holds_it_again(sleeve_scene):
    with SimBackend(sleeve_scene) as robot:
        z0 = robot.cloth_observation().vertices[:, 2].mean()
        robot.release("l_clamp")
        assert robot.gripped == {}
        for _ in range(10):
            robot.wait_for_tick()
        obs = robot.cloth_observation()
        drop = z0 - obs.vertices[:, 2].mean()
        assert drop > 0.5 * 9.81 * 0.2**2 * 0.8  # free fall over 0.2 s
        # the seed's grip: the vertices are held where they are now
        robot.grip(*HELD)
        where = robot.cloth_observation().vertices[sleeve_scene.grips[HELD].vertices]
        for _ in range(5):
            robot.wait_for_tick()
        assert _grip_error(robot) < 0.005
        now = robot.cloth_observation().vertices[sleeve_scene.grips[HELD].vertices]
        assert np.linalg.norm(now - where, axis=1).max() < 0.01


def test_undeclared_grip_names_the_declared_ones(sleeve_scene):
    with SimBackend(sleeve_scene) as robot:
        with pytest.raises(UnknownNameError, match="l_clamp:armhole"):
            robot.grip("r_hand", "armhole")


def test_joints_move_at_the_speed_limit_like_position_mode(sleeve_scene, rig):
    with SimBackend(sleeve_scene) as robot:
        j = rig.joint_index("r_elbow")
        q0 = robot.read_state().q
        target = q0.copy()
        target[j] += 1.0
        # bypass the tick box: a goal far away, as a servo would receive it
        robot._write_positions(target)
        robot.wait_for_tick()
        ctrl_step = robot.data.ctrl[j] - q0[j]
        assert ctrl_step == pytest.approx(rig.v_max[j] * rig.control_dt, rel=1e-6)
        for _ in range(60):
            robot.wait_for_tick()
        assert robot.read_state().q[j] == pytest.approx(target[j], abs=0.01)


def test_cloth_observation_is_the_live_flex(sleeve_scene):
    with SimBackend(sleeve_scene) as robot:
        robot.wait_for_tick()
        obs = robot.cloth_observation()
        assert obs.source == "sim" and obs.confidence is None
        assert obs.stamp == pytest.approx(robot.data.time)
        np.testing.assert_array_equal(obs.faces, sleeve_scene.garment.faces)
        verts, edges = robot.live_mesh()
        np.testing.assert_allclose(verts, obs.vertices)
        assert edges.shape[1] == 2 and edges.max() < len(verts)
        mesh, layers = robot.two_layer()
        n = len(verts)
        assert layers.shape == (2 * n, 3)
        gap = np.linalg.norm(layers[:n] - layers[n:], axis=1)
        np.testing.assert_allclose(gap, 2 * mesh.offset, rtol=1e-6)


def test_divergence_raises_with_a_reason(sleeve_scene):
    with SimBackend(sleeve_scene) as robot:
        robot.data.qvel[sleeve_scene.vertex_dofs[0, 0]] = np.nan
        with pytest.raises(SimulationError, match="warning|non-finite"):
            robot.wait_for_tick()


def test_realtime_mode_paces_ticks_to_the_wall_clock(sleeve_scene):
    with SimBackend(sleeve_scene, realtime=True) as robot:
        t0 = time.perf_counter()
        for _ in range(10):
            robot.wait_for_tick()
        assert time.perf_counter() - t0 >= 10 * robot.control_dt * 0.95


def test_capsules_include_the_rig_and_the_mannequin(assist_scene, rig):
    with SimBackend(assist_scene) as robot:
        caps = robot.capsules_world()
        names = [c[0] for c in caps]
        assert "r_forearm" in names and "forearm" in names
        hand = [c for c in caps if c[0] == "l_hand"][0]
        d = robot.data
        assert np.linalg.norm(hand[1] - d.body("l_hand").xpos) < 0.1


def test_cloth_contacts_report_forces_on_the_mannequin(assist_scene):
    with SimBackend(assist_scene) as robot:
        robot.wait_for_tick()
        c = robot.cloth_contacts()
        assert c.count > 0
        assert c.total_normal > 0 and c.max_normal <= c.total_normal
        assert any(k.startswith("body:") for k in c.per_body)
        # the body holds the draped cloth up: the net force on the cloth points up
        assert c.forces.sum(axis=0)[2] > 0
