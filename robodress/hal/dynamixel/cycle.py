"""How long one control cycle takes on the bus, from the config alone (pure).

A cycle is one (plain) Sync Read of every servo's state block and one Sync Write of
their goals. On the wire each byte is 10 bits (start, 8 data, stop); each servo
waits its Return Delay Time before its status packet; and the USB adapter holds a
reply for up to its latency timer, counted twice per read as the packet timeouts
count it (:attr:`robodress.hal.dynamixel.sdk_layer.GroupReader.timeout_ms`).
Fast Sync Read is not assumed: ``auto`` falls back to the plain read when a
firmware lacks it, and the plain read is the longer one.

A hardware config whose cycle does not fit in :data:`CYCLE_SHARE` of the control
period is refused at load (the rest of the period goes to the host's own work).
"""

from __future__ import annotations

from dataclasses import dataclass

#: Share of the control period the bus may take.
CYCLE_SHARE = 0.8

#: Header (4), id, length (2), instruction, CRC (2).
_PACKET_OVERHEAD = 10
#: Bits on the wire per byte (start, 8 data, stop).
_BITS_PER_BYTE = 10


@dataclass(frozen=True)
class CycleTime:
    """The parts of one cycle [ms]."""

    wire_ms: float
    return_delay_ms: float
    latency_ms: float

    @property
    def total_ms(self) -> float:
        return self.wire_ms + self.return_delay_ms + self.latency_ms


def cycle_time(
    n_servos: int,
    state_bytes: int,
    goal_bytes: int,
    baud: int,
    return_delay_us: float,
    latency_ms: float,
) -> CycleTime:
    """One Sync Read of ``state_bytes`` per servo and one Sync Write of ``goal_bytes``.

    Args:
        n_servos: Servos on the bus.
        state_bytes: Bytes of state read from each servo.
        goal_bytes: Bytes of goal written to each servo (4 for Goal Position).
        baud: Line speed [bit/s].
        return_delay_us: Each servo's Return Delay Time [us].
        latency_ms: The USB adapter's latency [ms].
    """
    n = n_servos
    read_request = _PACKET_OVERHEAD + 4 + n  # address (2), length (2), the ids
    replies = n * (_PACKET_OVERHEAD + 1 + state_bytes)  # each: error byte + data
    write = _PACKET_OVERHEAD + 4 + n * (1 + goal_bytes)  # address, length, id + goal each
    wire_s = (read_request + replies + write) * _BITS_PER_BYTE / baud
    return CycleTime(1e3 * wire_s, 1e-3 * n * return_delay_us, 2.0 * latency_ms)
