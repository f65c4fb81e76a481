"""Property tests of the one safety definition."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robodress.errors import SafetyError
from robodress.safety import CommandFilter, JointLimits, command_box

N = 4
LIMITS = JointLimits(
    q_min=np.array([-1.0, 0.0, -2.0, -0.5]),
    q_max=np.array([1.0, 2.4, 2.0, 0.5]),
    v_max=np.array([1.5, 2.4, 3.0, 0.5]),
    a_max=np.array([6.0, 10.0, 20.0, 2.0]),
)
DT = 0.02

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
vec = st.lists(finite, min_size=N, max_size=N).map(np.array)


@settings(max_examples=300, deadline=None)
@given(q=vec, v=vec, target=vec)
def test_box_lies_in_limits_and_speed_window(q, v, target):
    q = np.clip(q, LIMITS.q_min, LIMITS.q_max)
    box = command_box(LIMITS, q, v, DT)
    assert np.all(box.lower <= box.upper)
    assert np.all(box.lower >= LIMITS.q_min) and np.all(box.upper <= LIMITS.q_max)
    assert np.all(np.abs(box.lower - q) <= LIMITS.v_max * DT + 1e-12)
    assert np.all(np.abs(box.upper - q) <= LIMITS.v_max * DT + 1e-12)


@settings(max_examples=200, deadline=None)
@given(start=vec, targets=st.lists(vec, min_size=1, max_size=30))
def test_filtered_commands_never_break_limits_speed_or_acceleration(start, targets):
    f = CommandFilter(LIMITS, DT)
    f.reset(np.clip(start, LIMITS.q_min, LIMITS.q_max))
    q_prev, v_prev = f.q_cmd.copy(), np.zeros(N)
    for k, t in enumerate(targets):
        out = f.apply(t)
        assert np.all(out.q >= LIMITS.q_min - 1e-12) and np.all(out.q <= LIMITS.q_max + 1e-12)
        v = (out.q - q_prev) / DT
        assert np.all(np.abs(v) <= LIMITS.v_max + 1e-9)
        if k > 0:
            # Acceleration may only give way where a joint limit forces it.
            over = np.abs(v - v_prev) > LIMITS.a_max * DT + 1e-9
            at_limit = np.isclose(out.q, LIMITS.q_min) | np.isclose(out.q, LIMITS.q_max)
            assert np.all(~over | at_limit)
        q_prev, v_prev = out.q, v


def test_target_inside_the_box_passes_unchanged():
    f = CommandFilter(LIMITS, DT)
    f.reset(np.zeros(N))
    target = np.array([0.002, 0.003, -0.005, 0.0005])  # within a_max * dt^2 of rest
    out = f.apply(target)
    np.testing.assert_array_equal(out.q, target)
    assert not out.clipped.any() and not out.reasons


def test_clip_is_reported_per_joint():
    f = CommandFilter(LIMITS, DT)
    f.reset(np.zeros(N))
    out = f.apply(np.array([5.0, 0.0, 0.0, 0.0]))
    assert out.clipped.tolist() == [True, False, False, False]
    # From rest the acceleration bound is the tighter rule.
    assert out.q[0] == pytest.approx(LIMITS.a_max[0] * DT * DT)
    f.reset(np.array([-1.0, 0.0, 0.0, 0.0]))
    qs = [f.apply(np.array([5.0, 0.0, 0.0, 0.0])).q[0] for _ in range(100)]
    assert np.diff(qs).max() == pytest.approx(LIMITS.v_max[0] * DT)  # cruise at the speed limit
    assert "clipped joints [0]" in out.reasons[0]


def test_braking_keeps_a_fast_joint_from_overshooting_its_limit():
    f = CommandFilter(LIMITS, DT)
    f.reset(np.array([0.0, 1.0, 0.0, 0.0]))
    qs = [f.apply(np.array([5.0, 1.0, 0.0, 0.0])).q[0] for _ in range(200)]
    assert max(qs) <= LIMITS.q_max[0]
    v = np.diff(qs) / DT
    assert np.all(np.abs(np.diff(v)) <= LIMITS.a_max[0] * DT + 1e-6)


def test_lag_guard_holds_instead_of_pushing():
    f = CommandFilter(LIMITS, DT, lag_bound=np.full(N, 0.05))
    f.reset(np.zeros(N))
    first = f.apply(np.full(N, 0.001)).q
    out = f.apply(np.full(N, 0.002), q_measured=np.array([0.001, 0.001, -0.2, 0.001]))
    assert out.held
    np.testing.assert_array_equal(out.q, first)
    assert "joints [2]" in out.reasons[0]


@pytest.mark.parametrize(
    "bad", [np.array([np.nan, 0, 0, 0]), np.array([np.inf, 0, 0, 0]), np.zeros(3)]
)
def test_malformed_targets_are_refused(bad):
    f = CommandFilter(LIMITS, DT)
    f.reset(np.zeros(N))
    with pytest.raises(SafetyError):
        f.apply(bad)
    np.testing.assert_array_equal(f.q_cmd, np.zeros(N))


def test_speed_scale_must_be_a_fraction():
    with pytest.raises(SafetyError, match="speed_scale"):
        LIMITS.scaled(1.5)
    assert LIMITS.scaled(0.5).v_max[0] == pytest.approx(0.75)
