"""The bus cycle a hardware config is held to at load, against the wire times of FACTS.md."""

import pytest

from robodress.hal.dynamixel.cycle import CYCLE_SHARE, cycle_time


def test_the_wire_time_of_seven_servos_matches_the_packet_sizes():
    # 7 servos, 4-byte position, 1 Mbps: sync read 1.26 ms, sync write 0.49 ms on the wire.
    c = cycle_time(7, 4, 4, 1_000_000, return_delay_us=0.0, latency_ms=0.0)
    assert c.wire_ms == pytest.approx(1.26 + 0.49)
    c4 = cycle_time(7, 4, 4, 4_000_000, return_delay_us=0.0, latency_ms=0.0)
    assert c4.wire_ms == pytest.approx(0.32 + 0.12, abs=0.01)  # 0.315 + 0.1225 exactly


def test_return_delays_and_latency_add_up():
    c = cycle_time(13, 17, 4, 1_000_000, return_delay_us=500.0, latency_ms=16.0)
    assert c.return_delay_ms == pytest.approx(6.5) and c.latency_ms == pytest.approx(32.0)
    assert c.total_ms == pytest.approx(c.wire_ms + 38.5)
    # The FTDI default (16 ms timer, 500 us return delays) cannot keep 50 Hz: 80 % of 20 ms.
    assert c.total_ms > CYCLE_SHARE * 20.0
