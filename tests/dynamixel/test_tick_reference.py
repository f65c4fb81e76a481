"""Fresh or stale: servo Realtime Ticks against the host clock, with replies handled late."""

import numpy as np
import pytest

from robodress.hal.dynamixel.tick_reference import TICK_WRAP, TickReference

DT = 0.02  # a 50 Hz control period [s]
BOOT = np.array([1000, 20000])  # each servo's tick at host time 0 [ms]


def ticks_at(t_servo: float) -> np.ndarray:
    """Both servos' Realtime Ticks when they handle a read at host time ``t_servo`` [s]."""
    return (BOOT + int(t_servo * 1000)) % TICK_WRAP


def run(ref: TickReference, t: float, delay: float = 0.0, age: float = 0.0) -> np.ndarray:
    """A read sent at ``t``, answered ``delay`` late with a reply ``age`` old; its stale mask."""
    ticks = ticks_at(t + delay - age)
    stale = ref.stale(slice(None), ticks, t)
    if not stale.any():
        ref.take(slice(None), ticks, t, t + delay + 0.001)
    return stale


def test_prompt_replies_are_fresh_and_one_a_period_old_is_stale():
    ref = TickReference(2, stale_ms=500 * DT)
    assert not run(ref, 0.0).any()  # no reference yet: nothing is stale
    for k in range(1, 50):
        assert not run(ref, k * DT).any()
    assert run(ref, 50 * DT, age=DT).all()  # the answer to the read a period earlier
    assert not run(ref, 51 * DT).any()


def test_a_reply_handled_late_does_not_make_the_prompt_ones_after_it_stale():
    # The CI failure: one reply handled 12 ms after its read was sent (a loaded host) set
    # the reference, every prompt reply after it lagged that by 12 ms, more than half the
    # period, and none was taken again: three failed cycles stopped the rig.
    ref = TickReference(2, stale_ms=500 * DT)
    for k in range(10):
        run(ref, k * DT)
    assert not run(ref, 10 * DT, delay=0.012).any()  # fresh, only late
    for k in range(11, 200):
        assert not run(ref, k * DT).any(), k
    assert run(ref, 200 * DT, age=DT).all()  # a stale reply is still told


def test_the_reference_follows_a_servo_clock_that_runs_fast_or_slow():
    for rate in (1.005, 0.99):  # the servo's ms per host ms
        ref = TickReference(1, stale_ms=500 * DT)
        for k in range(3000):  # a minute at 50 Hz
            t = k * DT
            tick = np.array([int(rate * t * 1000) % TICK_WRAP])
            assert not ref.stale(slice(None), tick, t).any(), (rate, k)
            ref.take(slice(None), tick, t, t + 0.001)
        last = np.array([int(rate * t * 1000) % TICK_WRAP])  # the last reply, a period on
        assert ref.stale(slice(None), last, t + DT).all()


def test_a_servo_that_rebooted_is_a_new_clock():
    ref = TickReference(2, stale_ms=500 * DT)
    for k in range(10):
        run(ref, k * DT)
    t = 10 * DT
    rebooted = np.array([ticks_at(t)[0], 5000])  # the second restarted its tick
    ref.take(slice(None), rebooted, t, t + 0.001)
    nxt = np.array([ticks_at(t + DT)[0], 5000 + int(DT * 1000)])
    assert not ref.stale(slice(None), nxt, t + DT).any()
    old = np.array([ticks_at(t + DT)[0], 5000])  # its answer to the read before
    assert ref.stale(slice(None), old, t + DT).tolist() == [False, True]


def test_rows_are_judged_and_taken_per_servo():
    ref = TickReference(2, stale_ms=500 * DT)
    run(ref, 0.0)
    only_second = np.array([1])
    ref.take(only_second, ticks_at(DT)[1:], DT, DT + 0.001)
    late_first = ticks_at(2 * DT - DT)
    assert ref.stale(slice(None), late_first, 2 * DT).tolist() == [True, True]
    assert ref.stale(np.array([0]), ticks_at(2 * DT)[:1], 2 * DT).tolist() == [False]


def test_after_the_tick_wrapped_the_old_reference_is_dropped():
    ref = TickReference(1, stale_ms=500 * DT)
    ref.take(slice(None), np.array([100]), 0.0, 0.001)
    t = 40.0  # longer than the wrap (32.8 s) without a reply taken
    assert not ref.stale(slice(None), np.array([(100 + 40000) % TICK_WRAP]), t).any()


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="stale_ms"):
        TickReference(2, stale_ms=0.0)
