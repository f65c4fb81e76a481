"""Protocol 2.0 CRC-16 (polynomial 0x8005, zero start, no final XOR), fast in Python (pure).

:func:`crc16` takes two bytes per step from a table of every 16-bit word (built on
first use); :func:`crc16_fixed` uses the CRC's linearity for messages of a length
seen again and again (a cycle's packets): the CRC is the XOR of one table entry
per byte, one vectorised look-up.
"""

from __future__ import annotations

import struct

import numpy as np


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()
_CRC_WORDS: list[int] = []


def _crc_words() -> list[int]:
    """CRC of every two-byte word from a zero register (built on first use, ~30 ms)."""
    if not _CRC_WORDS:
        t = _CRC_TABLE
        for w in range(65536):
            c = t[w >> 8]
            _CRC_WORDS.append(((c << 8) ^ t[((c >> 8) ^ w) & 0xFF]) & 0xFFFF)
    return _CRC_WORDS


def crc16(data: bytes | bytearray, crc: int = 0) -> int:
    """Protocol 2.0 CRC-16 (polynomial 0x8005) of ``data``, continuing from ``crc``.

    Two bytes per step: a 16-bit register takes a whole word in one table look-up.
    """
    words = _CRC_WORDS or _crc_words()
    n = len(data)
    for w in struct.unpack_from(f">{n >> 1}H", data):
        crc = words[crc ^ w]
    if n & 1:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ data[n - 1]) & 0xFF]) & 0xFFFF
    return crc


_POSITION_TABLES: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _position_table(length: int) -> tuple[np.ndarray, np.ndarray]:
    """CRC of byte b at position i of a ``length``-byte message of zeros, flat at i * 256 + b.

    Returns:
        (table, shape (length * 256,); the offsets i * 256, shape (length,)).
    """
    table = np.array(_CRC_TABLE, dtype=np.int64)
    out = np.empty((length, 256), dtype=np.uint16)
    crc = table.copy()  # the byte last: its CRC alone
    out[length - 1] = crc
    for i in range(length - 2, -1, -1):  # each zero byte after it shifts the register once
        crc = ((crc << 8) ^ table[crc >> 8]) & 0xFFFF
        out[i] = crc
    return out.reshape(-1), np.arange(length, dtype=np.intp) * 256


def crc16_fixed(data: bytes | bytearray) -> int:
    """:func:`crc16` from a zero register, for messages of a length seen again and again.

    The CRC is linear (zero start, no final XOR), so it is the XOR of one table entry
    per byte: one vectorised look-up instead of a loop. A table per length, built once.
    """
    n = len(data)
    entry = _POSITION_TABLES.get(n)
    if entry is None:
        if n == 0 or n > 1024:
            return crc16(data)
        entry = _POSITION_TABLES[n] = _position_table(n)
    table, offsets = entry
    return int(np.bitwise_xor.reduce(table.take(offsets + np.frombuffer(data, np.uint8))))
