"""The HAL contract: every backend passes the same tests."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.errors import SafetyError, UnknownNameError
from robodress.hal.base import Backend

from .backends import BACKEND_FACTORIES


@pytest.fixture(params=sorted(BACKEND_FACTORIES))
def backend_and_ticks(request, rig):
    backend, ticks = BACKEND_FACTORIES[request.param](rig)
    yield backend, ticks
    backend.close()


def test_not_connected_refuses_commands(backend_and_ticks, rig):
    backend, _ = backend_and_ticks
    with pytest.raises(SafetyError, match="not connected"):
        backend.send_positions(rig.home)


def test_state_has_the_rig_shape(backend_and_ticks, rig):
    backend, _ = backend_and_ticks
    with backend:
        s = backend.read_state()
        assert s.q.shape == (rig.nq,) and s.qd.shape == (rig.nq,)
        assert np.all(s.q >= rig.q_min - 1e-3) and np.all(s.q <= rig.q_max + 1e-3)
        t0 = s.stamp
        t1 = backend.wait_for_tick()
        assert t1 > t0
        assert backend.read_state().stamp >= t1 - 1e-9


def test_small_move_is_applied(backend_and_ticks, rig):
    backend, ticks = backend_and_ticks
    with backend:
        q0 = backend.read_state().q
        target = q0.copy()
        j = rig.joint_index("r_elbow")
        target[j] = q0[j] + 0.01
        # From rest the acceleration bound spreads a 0.01 rad move over a few ticks.
        for _ in range(ticks + 20):
            report = backend.send_positions(target)
            backend.wait_for_tick()
        assert report.q_commanded[j] == pytest.approx(target[j])
        assert not report.clipped.any()
        assert backend.read_state().q[j] == pytest.approx(target[j], abs=2e-3)


def test_out_of_limit_target_is_clipped_to_the_speed_window(backend_and_ticks, rig):
    backend, _ = backend_and_ticks
    with backend:
        q0 = backend.read_state().q
        box = backend.command_box()
        report = backend.send_positions(q0 + 10.0)
        assert report.clipped.all()
        step = report.q_commanded - q0
        assert np.all(step > 0)
        assert np.all(step <= rig.v_max * rig.control_dt + 1e-9)
        assert np.all(step <= rig.a_max * rig.control_dt**2 + 1e-9)  # from rest
        assert np.all(report.q_commanded <= rig.q_max + 1e-12)
        assert box.contains(report.q_commanded)


def test_non_finite_target_is_refused_and_nothing_moves(backend_and_ticks, rig):
    backend, _ = backend_and_ticks
    with backend:
        q0 = backend.read_state().q
        bad = q0.copy()
        bad[0] = np.nan
        with pytest.raises(SafetyError, match="not finite"):
            backend.send_positions(bad)
        with pytest.raises(SafetyError, match="shape"):
            backend.send_positions(q0[:3])
        backend.wait_for_tick()
        assert np.allclose(backend.read_state().q, q0, atol=2e-3)


def test_unknown_effector_names_the_choices(backend_and_ticks):
    backend, _ = backend_and_ticks
    with backend:
        with pytest.raises(UnknownNameError, match="Available"):
            backend.grip("left_foot", "armhole")


def test_exception_inside_the_context_ends_in_a_safe_stop(backend_and_ticks, rig):
    backend, _ = backend_and_ticks
    stops = []
    original = backend._safe_stop

    def spy(q_hold):
        stops.append(q_hold.copy())
        original(q_hold)

    backend._safe_stop = spy
    with pytest.raises(RuntimeError, match="boom"):
        with backend:
            backend.send_positions(backend.read_state().q)
            raise RuntimeError("boom")
    assert len(stops) == 1
    assert not backend.connected


def test_cloth_observation_is_none_or_well_formed(backend_and_ticks):
    backend, _ = backend_and_ticks
    with backend:
        obs = backend.cloth_observation()
        if obs is not None:
            assert obs.vertices.ndim == 2 and obs.vertices.shape[1] == 3
            assert obs.faces.max() < len(obs.vertices)
            assert np.all(np.isfinite(obs.vertices))


def test_backend_is_a_backend(backend_and_ticks):
    assert isinstance(backend_and_ticks[0], Backend)


def test_hold_at_brakes_onto_a_far_pose_and_a_scale_change_ramps_in(backend_and_ticks, rig):
    backend, _ = backend_and_ticks
    with backend:
        q0 = backend.last_command()
        goal = q0.copy()
        j = rig.joint_index("r_elbow")
        goal[j] = q0[j] + 0.3  # far: many ticks away
        sent = [q0]
        for k in range(200):
            if k == 5:
                backend.set_speed_scale(0.5)
            sent.append(backend.hold_at(goal).q_commanded)
            backend.wait_for_tick()
            if backend.at_rest and np.array_equal(backend.last_command(), sent[-1]) and k > 10:
                break
        sent = np.array(sent)
        assert backend.speed_scale == 0.5 and backend.limits.v_max[j] == 0.5 * rig.v_max[j]
        np.testing.assert_allclose(sent[-1], goal, atol=1e-9)  # rests on it: no overshoot
        assert np.all(np.diff(sent[:, j]) >= -1e-12) and backend.give_ways == 0
        v = np.diff(sent[:, j]) / backend.control_dt
        assert np.abs(v).max() <= rig.v_max[j] + 1e-9
        assert np.abs(np.diff(v)).max() <= rig.a_max[j] * backend.control_dt + 1e-9
        assert np.abs(v[-20:]).max() <= 0.5 * rig.v_max[j] + 1e-9  # the lower scale holds
        for _ in range(40):  # hold(): a stop ramp that stays at rest
            assert np.array_equal(backend.hold().q_commanded, sent[-1])
            backend.wait_for_tick()
