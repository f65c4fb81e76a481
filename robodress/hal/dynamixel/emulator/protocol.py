"""Protocol 2.0 framing as a servo's firmware sees it (pure, independent of the SDK).

A packet is ``FF FF FD 00 ID LEN_L LEN_H INST PARAMS... CRC_L CRC_H`` where
``LEN`` counts INST, the (stuffed) parameters and the CRC, and the CRC-16
(polynomial 0x8005) covers every byte before it as sent, stuffing included.
Byte stuffing inserts an extra ``FD`` after any ``FF FF FD`` inside the
instruction and parameters. The receiver here de-stuffs on the fly, as the
firmware does: after ``FF FF FD`` in the parameters, an ``FD`` is dropped. So an
instruction whose parameters contain ``FF FF FD FD`` but were not stuffed
(dynamixel-sdk 4.1 computes the stuffing and sends the unstuffed packet) loses
a byte, exactly the mis-parse real servos make.
"""

from __future__ import annotations

from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
STATUS = 0x55

PING = 0x01
READ = 0x02
WRITE = 0x03
REG_WRITE = 0x04
ACTION = 0x05
FACTORY_RESET = 0x06
REBOOT = 0x08
CLEAR = 0x10
SYNC_READ = 0x82
SYNC_WRITE = 0x83
FAST_SYNC_READ = 0x8A
BULK_READ = 0x92
BULK_WRITE = 0x93
FAST_BULK_READ = 0x9A


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray, crc: int = 0) -> int:
    """CRC-16/BUYPASS of ``data``, continuing from ``crc``."""
    table = _CRC_TABLE
    for b in data:
        crc = ((crc << 8) ^ table[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes | bytearray) -> bytearray:
    """Insert ``FD`` after every ``FF FF FD`` in ``body`` (instruction/params)."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return out


def destuff(body: bytes | bytearray) -> bytearray:
    """Drop the ``FD`` that follows each ``FF FF FD`` (the receiver's view)."""
    out = bytearray()
    skip_next = False
    for b in body:
        if skip_next:
            skip_next = False
            if b == 0xFD:
                continue
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            skip_next = True
    return out


def frame(dxl_id: int, body: bytes | bytearray, stuffed: bool = True) -> bytes:
    """A complete packet: header, id, length, ``body`` (inst + params), CRC."""
    payload = stuff(body) if stuffed else bytearray(body)
    length = len(payload) + 2
    packet = bytearray(HEADER)
    packet += bytes((dxl_id, length & 0xFF, length >> 8))
    packet += payload
    crc = crc16(packet)
    packet += bytes((crc & 0xFF, crc >> 8))
    return bytes(packet)


def status_packet(dxl_id: int, error: int, params: bytes | bytearray = b"") -> bytes:
    """A stuffed status packet, as every servo sends it."""
    return frame(dxl_id, bytes((STATUS, error)) + bytes(params))


@dataclass(frozen=True)
class Instruction:
    """A received instruction packet.

    Attributes:
        dxl_id: Target id (0xFE for broadcast).
        instruction: Instruction code.
        params: Parameters after de-stuffing.
        crc_ok: False when the CRC did not match (the firmware ignores the packet).
    """

    dxl_id: int
    instruction: int
    params: bytes
    crc_ok: bool = True


class InstructionParser:
    """Incremental parser of the host's byte stream into :class:`Instruction` objects."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Instruction]:
        """Add received bytes; return every complete packet (bad CRC ones flagged)."""
        self._buf += data
        out = []
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 3 if len(buf) >= 3 else len(buf)
                del buf[: len(buf) - keep]
                break
            if start:
                del buf[:start]
            if len(buf) < 7:
                break
            length = buf[5] | (buf[6] << 8)
            if length < 3:
                del buf[:4]
                continue
            total = 7 + length
            if len(buf) < total:
                break
            packet = bytes(buf[:total])
            del buf[:total]
            crc_ok = crc16(packet[:-2]) == (packet[-2] | (packet[-1] << 8))
            body = destuff(packet[7:-2])
            out.append(Instruction(packet[4], body[0], bytes(body[1:]), crc_ok))
        return out
