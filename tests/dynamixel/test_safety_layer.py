"""The hardware safety rules, without a bus."""

import numpy as np
import pytest

from robodress.hal.dynamixel.safety_layer import (
    ReadOutcome,
    SafetyLayer,
    SafetyLimits,
    ServoFaultError,
    ServoInfo,
)

DT = 0.02
SERVOS = [ServoInfo(1, "l_shoulder_pitch", "XM540-W270"), ServoInfo(4, "l_elbow", "XM430-W350")]


@pytest.fixture
def layer():
    return SafetyLayer(SERVOS, SafetyLimits(max_failed_cycles=3), DT)


def ok(t, valid=(True, True), **kw):
    """A read of both servos (arrays in the layer's servo order: ids 1, 4)."""
    base = dict(hardware_error=(0, 0), temperature=(30.0, 30.0), voltage=(12.0, 12.0),
                bus_watchdog=(5, 5))
    base.update(kw)
    arrays = {k: np.array(v) for k, v in base.items()}
    return ReadOutcome(t, all(valid), np.array(valid), **arrays)


def test_a_good_fresh_read_allows_a_write_and_a_stale_one_does_not(layer):
    assert not layer.may_write(0.0)  # nothing read yet
    assert layer.on_read(ok(1.0)).stop is None
    assert layer.may_write(1.0 + DT)
    assert not layer.may_write(1.0 + 2 * DT)
    assert "stale" in layer.blocked_reason(1.0 + 2 * DT)


def test_a_failed_read_blocks_the_next_write(layer):
    layer.on_read(ok(1.0))
    assert layer.on_read(ReadOutcome(1.02, False)).stop is None
    assert not layer.may_write(1.021)
    assert "failed" in layer.blocked_reason(1.021)
    layer.on_read(ok(1.04))
    assert layer.may_write(1.041) and layer.failed_cycles == 0


def test_n_consecutive_failed_cycles_stop(layer):
    layer.on_read(ok(1.0))
    layer.on_read(ReadOutcome(1.02, False))
    layer.on_read(ReadOutcome(1.04, False))
    v = layer.on_read(ReadOutcome(1.06, False, unresponsive=(4,)))
    assert v.stop is not None and "3 consecutive failed cycles" in str(v.stop)
    assert "servo 4 (l_elbow, XM430-W350): does not answer" in str(v.stop)
    assert layer.on_read(ok(1.08)).stop is v.stop  # latched
    assert not layer.may_write(1.081)
    layer.clear()
    layer.on_read(ok(1.1))
    assert layer.may_write(1.1)


def test_a_hardware_error_stops_at_once_with_a_report(layer):
    v = layer.on_read(ok(1.0, hardware_error=(0, 0x24)))
    assert v.stop is not None
    text = str(ServoFaultError(v.stop))
    assert "servo 4 (l_elbow, XM430-W350)" in text
    assert "overheating error, overload error (Hardware Error Status 0x24)" in text
    assert v.stop.faults[0].bits == 0x24 and v.stop.faults[0].servo.dxl_id == 4


def test_a_hardware_error_in_a_partial_read_still_stops(layer):
    v = layer.on_read(ok(1.0, valid=(True, False), hardware_error=(0x20, 0)))
    assert v.stop is not None and v.stop.faults[0].servo.dxl_id == 1


def test_rows_without_fresh_data_are_not_judged(layer):
    v = layer.on_read(ok(1.0, valid=(True, False), hardware_error=(0, 0x20),
                         temperature=(30.0, 99.0), bus_watchdog=(5, -1)))
    assert v.stop is None and not layer.may_write(1.0)


def test_a_hardware_error_seen_only_through_the_alert_bit_stops(layer):
    v = layer.on_read(ReadOutcome(1.0, False, alerts={4: None}))
    assert v.stop is not None and v.stop.faults[0].servo.dxl_id == 4
    assert "Alert bit in its status packet; Hardware Error Status not read" in str(v.stop)
    layer.clear()
    v = layer.on_read(ReadOutcome(1.0, False, alerts={1: 0x01}))
    assert "input voltage error (Hardware Error Status 0x01)" in str(v.stop)


def test_a_tripped_bus_watchdog_stops_with_a_report(layer):
    v = layer.on_read(ok(1.0, bus_watchdog=(5, -1)))
    assert v.stop is not None and v.stop.reason.startswith("Bus Watchdog tripped")
    assert [f.kind for f in v.stop.faults] == ["watchdog"]
    text = str(ServoFaultError(v.stop))
    assert "servo 4 (l_elbow, XM430-W350): Bus Watchdog tripped (reads -1)" in text
    assert "rearm()" in text


def test_temperature_warns_once_then_stops(layer):
    v = layer.on_read(ok(1.0, temperature=(66.0, 30.0)))
    assert v.stop is None and len(v.warnings) == 1 and "temperature 66 C" in v.warnings[0]
    assert layer.on_read(ok(1.02, temperature=(67.0, 30.0))).warnings == ()
    v = layer.on_read(ok(1.04, temperature=(72.0, 30.0)))
    assert v.stop is not None and v.stop.faults[0].kind == "temperature"


def test_voltage_warns_near_the_bounds_and_stops_outside(layer):
    v = layer.on_read(ok(1.0, voltage=(10.3, 12.0)))
    assert v.stop is None and "voltage" in v.warnings[0]
    v = layer.on_read(ok(1.02, voltage=(12.0, 15.5)))
    assert v.stop is not None and "servo 4" in str(v.stop)
