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
            # From rest inside the limits the acceleration window never has to give way.
            assert np.all(np.abs(v - v_prev) <= LIMITS.a_max * DT + 1e-9)
        q_prev, v_prev = out.q, v
    assert f.give_ways == 0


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


def second_differences_ok(qs: np.ndarray, limits: JointLimits) -> bool:
    v = np.diff(qs, axis=0) / DT
    return bool(np.all(np.abs(v) <= limits.v_max + 1e-9)
                and np.all(np.abs(np.diff(v, axis=0)) <= limits.a_max * DT + 1e-9))


@settings(max_examples=100, deadline=None)
@given(start=vec, target=vec, k=st.integers(0, 40))
def test_seeking_a_far_target_brakes_ahead_and_rests_on_it(start, target, k):
    f = CommandFilter(LIMITS, DT)
    f.reset(np.clip(start, LIMITS.q_min, LIMITS.q_max))
    for _ in range(k):  # moving somewhere else first
        f.apply(np.clip(-target, LIMITS.q_min, LIMITS.q_max))
    goal = np.clip(target, LIMITS.q_min, LIMITS.q_max)
    qs = [f.q_cmd.copy()]
    for _ in range(600):
        qs.append(f.apply(goal, seek=True).q)
    qs = np.array(qs)
    np.testing.assert_allclose(qs[-1], goal, atol=1e-9)
    assert f.at_rest and f.give_ways == 0
    assert second_differences_ok(qs, LIMITS)
    if k == 0:  # from rest: every joint runs toward its goal and never past it
        d = np.sign(goal - qs[0])
        assert np.all((qs - qs[0]) * d >= -1e-12) and np.all((goal - qs) * d >= -1e-9)


def test_hold_ramps_to_rest_along_the_last_step():
    f = CommandFilter(LIMITS, DT)
    f.reset(np.zeros(N))
    for _ in range(30):
        f.apply(np.array([1.0, 2.0, 1.5, 0.4]))
    step = f.v_cmd / np.linalg.norm(f.v_cmd)
    qs = [f.q_cmd.copy()] + [f.hold() for _ in range(40)]
    qs = np.array(qs)
    assert f.at_rest and second_differences_ok(qs, LIMITS)
    moves = np.diff(qs, axis=0)
    moving = np.linalg.norm(moves, axis=1) > 0
    assert moving.sum() >= 2  # a ramp, not a dead stop
    # Every braking step runs on along the last step's direction (a straight line).
    np.testing.assert_allclose(moves[moving] / np.linalg.norm(moves[moving], axis=1)[:, None],
                               np.tile(step, (moving.sum(), 1)), atol=1e-9)


def test_a_speed_scale_change_ramps_in():
    f = CommandFilter(LIMITS, DT)
    f.reset(np.array([-1.0, 0.0, -2.0, -0.5]))
    far = np.array([1.0, 2.4, 2.0, 0.5])
    qs, scales = [f.q_cmd.copy()], [1.0]
    for k in range(400):
        if k == 20:  # cruising at full speed
            f.set_speed_scale(0.3)
        qs.append(f.apply(far).q)
        scales.append(f.speed_scale)
    qs, scales = np.array(qs), np.array(scales)
    v = np.diff(qs, axis=0) / DT
    a = np.diff(v, axis=0) / DT
    assert np.all(np.abs(v) <= LIMITS.v_max * scales[1:, None] + 1e-9)
    assert np.all(np.abs(a) <= LIMITS.a_max * scales[2:, None] ** 2 + 1e-6)
    assert 20 < np.flatnonzero(scales == 0.3)[0] and f.give_ways == 0
    assert np.all(np.diff(scales) <= 0)


def test_a_give_way_is_counted_and_the_limit_still_holds():
    f = CommandFilter(LIMITS, DT)
    f.reset(np.array([-1.0, 0.0, 0.0, 0.0]))
    top = np.array([5.0, 0.0, 0.0, 0.0])
    while f.q_cmd[0] < 0.6:  # fast toward the upper limit, on the braking curve
        f.apply(top)
    # Limits swapped in one tick (what the scale ramp never does): braking now needs more
    # room than is left before the joint limit, which wins over the acceleration window.
    f.limits = JointLimits(LIMITS.q_min, LIMITS.q_max, LIMITS.v_max, LIMITS.a_max * 0.05)
    outs = [f.apply(top) for _ in range(100)]
    assert f.give_ways > 0
    assert any("acceleration gave way on joints [0]" in r for o in outs for r in o.reasons)
    assert max(o.q[0] for o in outs) <= LIMITS.q_max[0]


def test_a_joint_outside_its_range_only_moves_toward_it():
    f = CommandFilter(LIMITS, DT)
    rest = np.array([-1.03, 0.0, 0.0, 0.0])  # 0.03 rad below joint 0's range
    f.reset(rest)
    assert f.apply(np.array([-2.0, 0.0, 0.0, 0.0])).q[0] == pytest.approx(-1.03)
    qs = [f.q_cmd.copy()] + [f.apply(np.zeros(N), seek=True).q for _ in range(200)]
    qs = np.array(qs)
    assert np.all(np.diff(qs[:, 0]) >= -1e-12) and qs[-1, 0] == pytest.approx(0.0)
    assert second_differences_ok(qs, LIMITS) and f.give_ways == 0
