"""Servo units <-> SI units (pure: no bus, no files, no clock).

A joint angle and a servo position relate by::

    q = direction * (ticks - zero_ticks - offset_ticks) * 2 pi / ticks_per_rev

``zero_ticks`` is the model's centre (2048 on the X series), ``offset_ticks``
the host-side calibration offset (0 when the offset lives in the servo's Homing
Offset register) and ``direction`` +1 or -1. Every function takes arrays of
shape (n,), one entry per servo, so a whole bus converts in one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class TickMap:
    """Per-servo conversion constants, each shape (n,).

    Attributes:
        direction: +1 or -1.
        offset_ticks: Host-side calibration offset [ticks].
        zero_ticks: Position value of the model's centre [ticks].
        ticks_per_rev: Resolution [ticks per revolution].
        velocity_unit: Velocity LSB [rad/s].
    """

    direction: np.ndarray
    offset_ticks: np.ndarray
    zero_ticks: np.ndarray
    ticks_per_rev: np.ndarray
    velocity_unit: np.ndarray

    @classmethod
    def single(
        cls,
        direction: int = 1,
        offset_ticks: int = 0,
        zero_ticks: int = 2048,
        ticks_per_rev: int = 4096,
        velocity_unit: float = 0.0239691227,
    ) -> TickMap:
        """A map for one servo."""
        return cls(
            np.array([direction], dtype=np.int64),
            np.array([offset_ticks], dtype=np.int64),
            np.array([zero_ticks], dtype=np.int64),
            np.array([ticks_per_rev], dtype=np.int64),
            np.array([velocity_unit], dtype=float),
        )

    @property
    def rad_per_tick(self) -> np.ndarray:
        """Angle of one tick [rad], shape (n,)."""
        return TWO_PI / self.ticks_per_rev

    def to_rad(self, ticks: np.ndarray) -> np.ndarray:
        """Joint angles [rad] from Present Position values [ticks]."""
        centred = np.asarray(ticks, dtype=np.int64) - self.zero_ticks - self.offset_ticks
        return self.direction * centred * self.rad_per_tick

    def to_ticks(self, q: np.ndarray) -> np.ndarray:
        """Goal Position values [ticks] (nearest tick) for joint angles ``q`` [rad]."""
        centred = np.rint(np.asarray(q, dtype=float) * self.direction / self.rad_per_tick)
        return centred.astype(np.int64) + self.zero_ticks + self.offset_ticks

    def velocity_to_rad_s(self, raw: np.ndarray) -> np.ndarray:
        """Joint velocities [rad/s] from Present Velocity values (signed LSB)."""
        return self.direction * np.asarray(raw, dtype=float) * self.velocity_unit

    def delta_ticks(self, dq: np.ndarray) -> np.ndarray:
        """Size of an angle difference ``dq`` [rad] in ticks (unsigned, fractional)."""
        return np.abs(np.asarray(dq, dtype=float)) / self.rad_per_tick


def profile_velocity_units(v_max: np.ndarray, velocity_unit: np.ndarray) -> np.ndarray:
    """Profile Velocity values for speed limits ``v_max`` [rad/s], never above the limit.

    0 means "no limit" to the servo, so the result is at least 1 LSB.
    """
    return np.maximum(np.floor(np.asarray(v_max) / velocity_unit), 1).astype(np.int64)


def profile_acceleration_units(a_max: np.ndarray, unit: float) -> np.ndarray:
    """Profile Acceleration values for limits ``a_max`` [rad/s^2] (at least 1 LSB)."""
    return np.maximum(np.floor(np.asarray(a_max) / unit), 1).astype(np.int64)


def to_signed(value: int, size: int) -> int:
    """Two's complement of an unsigned ``size``-byte value."""
    bits = 8 * size
    value &= (1 << bits) - 1
    return value - (1 << bits) if value >= 1 << (bits - 1) else value


def to_unsigned(value: int, size: int) -> int:
    """The unsigned ``size``-byte pattern of a (possibly negative) value."""
    return int(value) & ((1 << (8 * size)) - 1)


def pack(value: int, size: int) -> list[int]:
    """Little-endian bytes of ``value`` (negative values in two's complement)."""
    v = to_unsigned(value, size)
    return [(v >> (8 * i)) & 0xFF for i in range(size)]


def unpack(data: bytes | bytearray | list[int], signed: bool = False) -> int:
    """Integer from little-endian bytes."""
    value = 0
    for i, b in enumerate(data):
        value |= int(b) << (8 * i)
    return to_signed(value, len(data)) if signed else value
