"""A daisy chain of emulated servos answering Protocol 2.0 instructions, with fault injection.

:meth:`ServoChain.handle` takes one received instruction and the host's line
speed and returns the bytes the servos put on the bus. A servo only sees
packets sent at its own baud rate. Status packets are stuffed; the Fast Sync
Read reply is one unstuffed packet in which each servo appends
``error, id, data, CRC`` (the CRC running over the whole packet so far). In a
(Fast) Sync Read each servo answers after the one before it, so a silent
servo also silences the ones after it in the list.

Faults (all per reply, drawn from a seeded ``random.Random``): dropped replies,
corrupted replies (one byte flipped), late replies (held back and sent just
before the next reply, after the host gave up on them), a silenced servo,
hardware errors, and a vanished port (handled by the server).
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from robodress.hal.dynamixel.emulator import protocol as p
from robodress.hal.dynamixel.emulator.servo import (
    ERR_DATA_LENGTH,
    ERR_INSTRUCTION,
    EmulatedServo,
    ServoSpec,
)
from robodress.hal.dynamixel.registers import FAST_SYNC_READ_MIN_FIRMWARE


@dataclass
class FaultConfig:
    """Reply faults, each a probability per reply in [0, 1]."""

    drop_rate: float = 0.0
    corrupt_rate: float = 0.0


@dataclass
class ChainStats:
    """Counters of what the chain saw and did."""

    instructions: int = 0
    bad_crc: int = 0
    wrong_baud: int = 0
    replies: int = 0
    dropped: int = 0
    corrupted: int = 0
    rejected_writes: int = 0


@dataclass
class ServoChain:
    """The servos on one bus and how they answer."""

    servos: dict[int, EmulatedServo]
    rng: random.Random
    faults: FaultConfig = field(default_factory=FaultConfig)
    stats: ChainStats = field(default_factory=ChainStats)
    boot_time: float = 0.0
    hold_next: int = 0
    drop_next: int = 0
    _held: list[bytes] = field(default_factory=list)

    @classmethod
    def build(cls, specs: list[ServoSpec], now: float, seed: int = 0) -> ServoChain:
        servos = {s.dxl_id: EmulatedServo(s, now) for s in specs}
        return cls(servos, random.Random(seed))

    def unobserved(self, seconds: float, since: float) -> None:
        """Credit every servo's Bus Watchdog with time the emulator could not listen.

        Args:
            seconds: How long it could not listen [s].
            since: When that began [s]; a trip already due then is recorded first.
        """
        for servo in self.servos.values():
            servo.update(since)
            servo.unobserved(seconds)

    # --- dispatch ------------------------------------------------------------------------
    def handle(self, ins: p.Instruction, baud: int, now: float) -> bytes:
        """The bytes the chain replies to ``ins`` received at ``baud`` [bit/s]."""
        self.stats.instructions += 1
        if not ins.crc_ok:
            self.stats.bad_crc += 1
            return b""
        listening = {
            s.dxl_id: s for s in self.servos.values() if s.baud == baud and s.answers(now)
        }
        if not listening:
            self.stats.wrong_baud += 1
            return b""
        code = ins.instruction
        if ins.dxl_id != p.BROADCAST_ID:
            servo = listening.get(ins.dxl_id)
            if servo is None:
                return b""
            servo.touch(now)
            return self._unicast(servo, ins, now)
        for s in listening.values():
            s.update(now)
        if code == p.PING:
            return b"".join(self._reply(s, s.error_byte, self._ping_params(s))
                            for s in sorted(listening.values(), key=lambda s: s.dxl_id))
        if code in (p.SYNC_READ, p.FAST_SYNC_READ):
            return self._sync_read(ins, listening, now, fast=code == p.FAST_SYNC_READ)
        if code == p.SYNC_WRITE:
            self._sync_write(ins, listening, now)
        elif code == p.BULK_READ:
            return self._bulk_read(ins, listening, now)
        elif code == p.BULK_WRITE:
            self._bulk_write(ins, listening, now)
        elif code == p.REBOOT:
            for s in listening.values():
                s.reboot(now, self.boot_time)
        return b""

    def _unicast(self, s: EmulatedServo, ins: p.Instruction, now: float) -> bytes:
        code, params = ins.instruction, ins.params
        level = s.status_return_level
        if code == p.PING:
            return self._reply(s, s.error_byte, self._ping_params(s))
        if code == p.READ:
            if len(params) != 4:
                return self._reply(s, ERR_DATA_LENGTH) if level >= 1 else b""
            address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            err, data = s.read(address, length)
            return self._reply(s, err | s.error_byte, data) if level >= 1 else b""
        if code == p.WRITE:
            if len(params) < 3:
                return self._reply(s, ERR_DATA_LENGTH) if level >= 2 else b""
            old_id = s.dxl_id
            err = s.write(params[0] | params[1] << 8, params[2:])
            if err:
                self.stats.rejected_writes += 1
            reply = self._reply(s, err | s.error_byte, dxl_id=old_id) if level >= 2 else b""
            if s.dxl_id != old_id:  # the new id takes effect after the status packet
                self.servos.pop(old_id, None)
                self.servos[s.dxl_id] = s
            return reply
        if code == p.REBOOT:
            reply = self._reply(s, 0) if level >= 2 else b""
            s.reboot(now, self.boot_time)
            return reply
        return self._reply(s, ERR_INSTRUCTION | s.error_byte) if level >= 2 else b""

    @staticmethod
    def _ping_params(s: EmulatedServo) -> bytes:
        number = s.table.number
        return bytes((number & 0xFF, number >> 8, s.spec.firmware))

    # --- group instructions --------------------------------------------------------------
    def _sync_read(
        self, ins: p.Instruction, listening: dict[int, EmulatedServo], now: float, fast: bool
    ) -> bytes:
        params = ins.params
        if len(params) < 5:
            return b""
        address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
        ids = list(params[4:])
        for i in ids:
            if i in listening:
                listening[i].touch(now)
        if not fast:
            out = bytearray()
            for i in ids:
                s = listening.get(i)
                if s is None or s.status_return_level < 1:
                    break  # the next servo waits for this one's status packet
                err, data = s.read(address, length)
                out += self._reply(s, err | s.error_byte, data)
            return bytes(out)
        # Fast Sync Read: one packet, each servo appends its part; unstuffed.
        total_len = 1 + (length + 4) * len(ids)
        packet = bytearray(p.HEADER) + bytes((p.BROADCAST_ID, total_len & 0xFF, total_len >> 8))
        packet.append(p.STATUS)
        crc = p.crc16(packet)
        for i in ids:
            s = listening.get(i)
            if s is None or s.spec.firmware < FAST_SYNC_READ_MIN_FIRMWARE:
                break
            err, data = s.read(address, length)
            part = bytes((err | s.error_byte, i)) + data
            crc = p.crc16(part, crc)  # the CRC runs over the whole packet so far
            seal = bytes((crc & 0xFF, crc >> 8))
            packet += part + seal
            crc = p.crc16(seal, crc)
        if len(packet) == 8:
            return b""  # the first servo did not answer: nothing on the bus
        # An incomplete packet stops where the chain broke: the host times out on it.
        return self._fault(bytes(packet))

    def _sync_write(self, ins: p.Instruction, listening: dict[int, EmulatedServo], now: float):
        params = ins.params
        if len(params) < 4:
            return
        address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
        body = params[4:]
        step = 1 + length
        for k in range(0, len(body) - step + 1, step):
            s = listening.get(body[k])
            if s is not None:
                s.touch(now)
                if s.write(address, body[k + 1 : k + step]):
                    self.stats.rejected_writes += 1

    def _bulk_read(self, ins: p.Instruction, listening: dict[int, EmulatedServo], now: float):
        out = bytearray()
        params = ins.params
        for k in range(0, len(params) - 4, 5):
            s = listening.get(params[k])
            if s is None:
                break
            s.touch(now)
            address = params[k + 1] | params[k + 2] << 8
            length = params[k + 3] | params[k + 4] << 8
            err, data = s.read(address, length)
            out += self._reply(s, err | s.error_byte, data)
        return bytes(out)

    def _bulk_write(self, ins: p.Instruction, listening: dict[int, EmulatedServo], now: float):
        params, k = ins.params, 0
        while k + 5 <= len(params):
            address = params[k + 1] | params[k + 2] << 8
            length = params[k + 3] | params[k + 4] << 8
            s = listening.get(params[k])
            data = params[k + 5 : k + 5 + length]
            if s is not None:
                s.touch(now)
                if s.write(address, data):
                    self.stats.rejected_writes += 1
            k += 5 + length

    # --- replies and faults --------------------------------------------------------------
    def _reply(
        self, s: EmulatedServo, error: int, params: bytes = b"", dxl_id: int | None = None
    ) -> bytes:
        packet = p.status_packet(s.dxl_id if dxl_id is None else dxl_id, error, params)
        return self._fault(packet)

    def _fault(self, packet: bytes) -> bytes:
        self.stats.replies += 1
        f = self.faults
        if self.drop_next > 0:
            self.drop_next -= 1
            self.stats.dropped += 1
            return b""
        if f.drop_rate and self.rng.random() < f.drop_rate:
            self.stats.dropped += 1
            return b""
        if f.corrupt_rate and self.rng.random() < f.corrupt_rate:
            self.stats.corrupted += 1
            k = self.rng.randrange(4, len(packet))
            flipped = packet[k] ^ (1 << self.rng.randrange(8))
            packet = packet[:k] + bytes((flipped,)) + packet[k + 1 :]
        if self.hold_next > 0:  # a late reply: it comes out just before the next one
            self.hold_next -= 1
            self._held.append(packet)
            return b""
        if self._held:
            packet = b"".join(self._held) + packet
            self._held.clear()
        return packet
