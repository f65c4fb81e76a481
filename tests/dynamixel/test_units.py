import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robodress.hal.dynamixel.units import (
    TickMap,
    pack,
    profile_acceleration_units,
    profile_velocity_units,
    to_signed,
    to_unsigned,
    unpack,
)

maps = st.builds(
    TickMap.single,
    direction=st.sampled_from([-1, 1]),
    offset_ticks=st.integers(-4096, 4096),
    zero_ticks=st.sampled_from([0, 2048]),
    ticks_per_rev=st.sampled_from([4096, 524288]),
)


@given(maps, st.floats(-20.0, 20.0))
def test_rad_ticks_round_trip_is_within_one_tick(tm, q):
    back = tm.to_rad(tm.to_ticks(np.array([q])))
    assert abs(back[0] - q) <= 0.5 * tm.rad_per_tick[0] + 1e-12


@given(maps, st.integers(-1_000_000, 1_000_000))
def test_ticks_rad_round_trip_is_exact(tm, ticks):
    assert tm.to_ticks(tm.to_rad(np.array([ticks])))[0] == ticks


@given(st.integers(-4000, 4000), st.integers(1, 2000))
def test_direction_flips_the_sign_of_motion(offset, step):
    up, down = TickMap.single(1, offset), TickMap.single(-1, offset)
    t = np.array([2048 + offset, 2048 + offset + step])
    assert np.diff(up.to_rad(t))[0] > 0 > np.diff(down.to_rad(t))[0]
    assert up.to_rad(t[:1])[0] == 0.0 == down.to_rad(t[:1])[0]


def test_offset_moves_the_zero():
    tm = TickMap.single(1, 100)
    assert tm.to_ticks(np.array([0.0]))[0] == 2148
    assert tm.to_rad(np.array([2148 + 1024]))[0] == pytest.approx(np.pi / 2)


def test_velocity_uses_the_model_unit_and_direction():
    tm = TickMap.single(-1, velocity_unit=0.0239691227)
    assert tm.velocity_to_rad_s(np.array([100]))[0] == pytest.approx(-2.39691227)


@given(st.integers(-(2**31), 2**31 - 1))
def test_signed_round_trip(v):
    assert to_signed(to_unsigned(v, 4), 4) == v
    assert unpack(pack(v, 4), signed=True) == v


def test_getdata_style_unsigned_values_become_negative():
    assert to_signed(4294967291, 4) == -5
    assert to_signed(0xFFFF, 2) == -1


def test_profile_units_never_exceed_the_limit_and_are_never_zero():
    unit = 0.0239691227
    v = profile_velocity_units(np.array([2.41, 1e-6]), unit)
    assert v[0] * unit <= 2.41 and (v[0] + 1) * unit > 2.41
    assert v[1] == 1  # 0 would mean "unlimited" to the servo
    assert profile_acceleration_units(np.array([0.0]), 0.37)[0] == 1
