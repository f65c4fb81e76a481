"""The command filter's box computed ahead (while the bus is busy) changes nothing."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from robodress.safety import CommandFilter, JointLimits

N = 4
LIMITS = JointLimits(
    q_min=np.array([-1.0, 0.0, -2.0, -0.5]),
    q_max=np.array([1.0, 2.4, 2.0, 0.5]),
    v_max=np.array([1.5, 2.4, 3.0, 0.5]),
    a_max=np.array([6.0, 10.0, 20.0, 2.0]),
)
finite = st.floats(-5, 5, allow_nan=False, allow_infinity=False)
vec = st.lists(finite, min_size=N, max_size=N).map(np.array)
#: Between prepare() and apply(): nothing, a hold, a reset, or a prepare that is never used.
between = st.sampled_from(["none", "hold", "reset", "apply_other"])


@settings(max_examples=150, deadline=None)
@given(start=vec, steps=st.lists(st.tuples(vec, between, st.booleans()), min_size=1,
                                 max_size=25))
def test_prepared_filter_gives_the_same_commands(start, steps):
    plain, ahead = CommandFilter(LIMITS, 0.02), CommandFilter(LIMITS, 0.02)
    q0 = np.clip(start, LIMITS.q_min, LIMITS.q_max)
    plain.reset(q0)
    ahead.reset(q0)
    for target, event, prepare in steps:
        if prepare:
            ahead.prepare()
        if event == "hold":
            np.testing.assert_array_equal(plain.hold(), ahead.hold())
        elif event == "reset":
            plain.reset(target * 0.1)
            ahead.reset(target * 0.1)
        elif event == "apply_other":
            np.testing.assert_array_equal(plain.apply(-target).q, ahead.apply(-target).q)
        a, b = plain.apply(target), ahead.apply(target)
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.clipped, b.clipped)
        assert a.reasons == b.reasons and a.held == b.held
        np.testing.assert_array_equal(plain.v_cmd, ahead.v_cmd)


def test_a_prepared_box_is_used_only_for_the_state_it_was_made_for():
    f = CommandFilter(LIMITS, 0.02)
    f.reset(np.zeros(N))
    f.prepare()
    box = f._prepared[-1]
    assert f._next_box() is box
    f.apply(np.full(N, 0.001))
    assert f._next_box() is not box  # the last command moved on
