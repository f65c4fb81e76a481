"""A daisy chain of emulated servos answering Protocol 2.0 instructions, with fault injection.

:meth:`ServoChain.handle` takes one received instruction and the host's line
speed and returns the bytes the servos put on the bus. A servo only sees
packets sent at its own baud rate. Status packets are stuffed; the Fast Sync
Read reply is one unstuffed packet in which each servo appends
``error, id, data, CRC`` (the CRC running over the whole packet so far). In a
(Fast) Sync Read each servo answers after the one before it, so a silent
servo also silences the ones after it in the list.

Two servos may share an id (:attr:`ServoChain.twins`, as when a new servo keeps its
factory id): both obey every instruction to that id and answer together, their status
packets colliding on the wire as a wired AND of the bytes (identical packets pass
unharmed; packets that differ, e.g. in Present Position, fail their CRC).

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

#: The servos that hear an instruction, by id (more than one where servos share an id).
Listening = dict[int, list[EmulatedServo]]


def collide(packets: list[bytes]) -> bytes:
    """What the host reads when these status packets go on the wire at once (wired AND).

    Identical packets read as one; where they differ the bytes mix, and the CRC fails.
    """
    packets = [x for x in packets if x]
    if not packets:
        return b""
    if all(x == packets[0] for x in packets[1:]):
        return packets[0]
    size = max(len(x) for x in packets)
    out = bytearray(b"\xff" * size)
    for x in packets:
        for k, byte in enumerate(x):
            out[k] &= byte
    return bytes(out)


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
    #: Further servos on an id that ``servos`` already has, by id.
    twins: dict[int, list[EmulatedServo]] = field(default_factory=dict)
    faults: FaultConfig = field(default_factory=FaultConfig)
    stats: ChainStats = field(default_factory=ChainStats)
    boot_time: float = 0.0
    hold_next: int = 0
    drop_next: int = 0
    _held: list[bytes] = field(default_factory=list)

    @classmethod
    def build(cls, specs: list[ServoSpec], now: float, seed: int = 0) -> ServoChain:
        """A chain of ``specs``; a repeated id makes servos that share it (twins)."""
        chain = cls({}, random.Random(seed))
        for spec in specs:
            chain._attach(EmulatedServo(spec, now))
        return chain

    @property
    def every_servo(self) -> list[EmulatedServo]:
        """Every servo on the bus, those sharing an id included."""
        return [*self.servos.values(), *(t for ts in self.twins.values() for t in ts)]

    def _attach(self, s: EmulatedServo) -> None:
        if s.dxl_id in self.servos:
            self.twins.setdefault(s.dxl_id, []).append(s)
        else:
            self.servos[s.dxl_id] = s

    def _detach(self, s: EmulatedServo, dxl_id: int) -> None:
        shared = self.twins.get(dxl_id, [])
        if self.servos.get(dxl_id) is s:
            del self.servos[dxl_id]
            if shared:
                self.servos[dxl_id] = shared.pop(0)
        elif s in shared:
            shared.remove(s)
        if not shared:
            self.twins.pop(dxl_id, None)

    def unobserved(self, seconds: float, since: float) -> None:
        """Credit every servo's Bus Watchdog with time the emulator could not listen.

        Args:
            seconds: How long it could not listen [s].
            since: When that began [s]; a trip already due then is recorded first.
        """
        for servo in self.every_servo:
            servo.update(since)
            servo.unobserved(seconds)

    # --- dispatch ------------------------------------------------------------------------
    def handle(self, ins: p.Instruction, baud: int, now: float) -> bytes:
        """The bytes the chain replies to ``ins`` received at ``baud`` [bit/s]."""
        self.stats.instructions += 1
        if not ins.crc_ok:
            self.stats.bad_crc += 1
            return b""
        listening: Listening = {}
        for s in self.every_servo:
            if s.baud == baud and s.answers(now):
                listening.setdefault(s.dxl_id, []).append(s)
        if not listening:
            self.stats.wrong_baud += 1
            return b""
        code = ins.instruction
        if ins.dxl_id != p.BROADCAST_ID:
            group = listening.get(ins.dxl_id, [])
            for servo in group:
                servo.touch(now)
            return collide([self._unicast(servo, ins, now) for servo in group])
        for group in listening.values():
            for s in group:
                s.update(now)
        if code == p.PING:
            return b"".join(
                collide([self._reply(s, s.error_byte, self._ping_params(s)) for s in group])
                for _, group in sorted(listening.items())
            )
        if code in (p.SYNC_READ, p.FAST_SYNC_READ):
            return self._sync_read(ins, listening, now, fast=code == p.FAST_SYNC_READ)
        if code == p.SYNC_WRITE:
            self._sync_write(ins, listening, now)
        elif code == p.BULK_READ:
            return self._bulk_read(ins, listening, now)
        elif code == p.BULK_WRITE:
            self._bulk_write(ins, listening, now)
        elif code == p.REBOOT:
            for group in listening.values():
                for s in group:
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
                self._detach(s, old_id)
                self._attach(s)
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
        self, ins: p.Instruction, listening: Listening, now: float, fast: bool
    ) -> bytes:
        params = ins.params
        if len(params) < 5:
            return b""
        address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
        ids = list(params[4:])
        for i in ids:
            for s in listening.get(i, []):
                s.touch(now)
        if not fast:
            out = bytearray()
            for i in ids:
                group = [s for s in listening.get(i, []) if s.status_return_level >= 1]
                if not group:
                    break  # the next servo waits for this one's status packet
                replies = []
                for s in group:
                    err, data = s.read(address, length)
                    replies.append(self._reply(s, err | s.error_byte, data))
                out += collide(replies)
            return bytes(out)
        # Fast Sync Read: one packet, each servo appends its part; unstuffed.
        total_len = 1 + (length + 4) * len(ids)
        packet = bytearray(p.HEADER) + bytes((p.BROADCAST_ID, total_len & 0xFF, total_len >> 8))
        packet.append(p.STATUS)
        crc = p.crc16(packet)
        for i in ids:
            group = listening.get(i, [])
            if not group or any(s.spec.firmware < FAST_SYNC_READ_MIN_FIRMWARE for s in group):
                break
            parts = []
            for s in group:
                err, data = s.read(address, length)
                part = bytes((err | s.error_byte, i)) + data
                seal_crc = p.crc16(part, crc)  # the CRC runs over the whole packet so far
                parts.append(part + bytes((seal_crc & 0xFF, seal_crc >> 8)))
            chunk = collide(parts)
            packet += chunk
            crc = p.crc16(chunk, crc)
        if len(packet) == 8:
            return b""  # the first servo did not answer: nothing on the bus
        # An incomplete packet stops where the chain broke: the host times out on it.
        return self._fault(bytes(packet))

    def _sync_write(self, ins: p.Instruction, listening: Listening, now: float):
        params = ins.params
        if len(params) < 4:
            return
        address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
        body = params[4:]
        step = 1 + length
        for k in range(0, len(body) - step + 1, step):
            for s in listening.get(body[k], []):
                s.touch(now)
                if s.write(address, body[k + 1 : k + step]):
                    self.stats.rejected_writes += 1

    def _bulk_read(self, ins: p.Instruction, listening: Listening, now: float):
        out = bytearray()
        params = ins.params
        for k in range(0, len(params) - 4, 5):
            group = listening.get(params[k], [])
            if not group:
                break
            address = params[k + 1] | params[k + 2] << 8
            length = params[k + 3] | params[k + 4] << 8
            replies = []
            for s in group:
                s.touch(now)
                err, data = s.read(address, length)
                replies.append(self._reply(s, err | s.error_byte, data))
            out += collide(replies)
        return bytes(out)

    def _bulk_write(self, ins: p.Instruction, listening: Listening, now: float):
        params, k = ins.params, 0
        while k + 5 <= len(params):
            address = params[k + 1] | params[k + 2] << 8
            length = params[k + 3] | params[k + 4] << 8
            data = params[k + 5 : k + 5 + length]
            for s in listening.get(params[k], []):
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
