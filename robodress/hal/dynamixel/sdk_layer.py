"""Subclasses of dynamixel-sdk 4.1's classes that handle its known behaviour (never patches).

- :class:`DxlPort` (``PortHandler``): packet timeouts from the port's real latency
  instead of the 16 ms constant; waits on ``select`` instead of spinning while a
  reply is due; a monotonic clock; 4.5 Mbps accepted; a vanished port raises
  :class:`PortLostError`; broadcast ping waits only as long as asked.
- :class:`StuffingPacketHandler` (``Protocol2PacketHandler``): sends the byte-stuffed
  packet the SDK computes and then drops; a table-driven CRC (two bytes per step).
- :class:`GroupStateRead` (``GroupSyncRead``): keeps every servo's status error byte
  (the Alert bit), takes status packets in any order, and reports which ids are
  missing instead of returning 0 for them. The instruction packet the SDK builds
  on the first read is kept and sent as is afterwards; a Fast Sync Read reply is
  taken in one piece and checked with one CRC (segment by segment only when broken).
- :class:`~robodress.hal.dynamixel.goal_write.GoalSyncWrite` (``GroupSyncWrite``, in
  its own module): a Sync Write of one value per servo from an array.
"""

from __future__ import annotations

import os
import select
import termios
import time
from collections.abc import Callable
from pathlib import Path

import serial
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncRead,
    PortHandler,
    Protocol2PacketHandler,
)
from dynamixel_sdk.protocol2_packet_handler import (
    PKT_HEADER0,
    PKT_HEADER1,
    PKT_HEADER2,
    PKT_ID,
    PKT_LENGTH_H,
    PKT_LENGTH_L,
    PKT_RESERVED,
    TXPACKET_MAX_LEN,
)
from dynamixel_sdk.robotis_def import COMM_PORT_BUSY, COMM_TX_ERROR, COMM_TX_FAIL

from robodress.errors import HardwareError
from robodress.hal.dynamixel.crc import crc16, crc16_fixed

#: Line speeds the SDK accepts, plus the servos' 4.5 Mbps.
SUPPORTED_BAUDS = sorted(
    {9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1_000_000,
     1_152_000, 2_000_000, 2_500_000, 3_000_000, 3_500_000, 4_000_000, 4_500_000}
)


_PORT_ERRORS = (serial.SerialException, OSError, termios.error, TypeError)


class PortLostError(HardwareError):
    """The serial port disappeared (unplugged adapter, closed pty)."""


def detect_latency_ms(port: str) -> float | None:
    """The FTDI latency timer [ms] of a ``/dev/ttyUSB*`` port, or None when it has none."""
    try:
        name = Path(os.path.realpath(port)).name
    except OSError:
        return None
    timer = Path(f"/sys/bus/usb-serial/devices/{name}/latency_timer")
    try:
        return float(timer.read_text().strip())
    except (OSError, ValueError):
        return None


class DxlPort(PortHandler):
    """``PortHandler`` with real-latency timeouts and blocking waits (see the module docstring).

    Args:
        port_name: Device path.
        latency_ms: The adapter's latency [ms] (FTDI latency timer; 0 for a pty).
        slack_ms: Added to every timeout [ms] (OS scheduling, the servos' processing).

    Attributes:
        cap_ms: When set, an upper bound on every packet timeout [ms] (the state reader
            sets it from the reply times it measured, so a lost reply costs little).
    """

    def __init__(self, port_name: str, latency_ms: float = 1.0, slack_ms: float = 1.0) -> None:
        super().__init__(port_name)
        self.latency_ms = latency_ms
        self.slack_ms = slack_ms
        self.window_ms: float | None = None
        self.cap_ms: float | None = None

    def getCurrentTime(self) -> float:  # noqa: N802 - SDK name
        return time.monotonic() * 1000.0

    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = (
            self.tx_time_per_byte * packet_length + 2.0 * self.latency_ms + self.slack_ms
        )
        if self.cap_ms is not None:  # a measured bound on the reply time (see StateReader)
            self.packet_timeout = min(self.packet_timeout, self.cap_ms)

    def setPacketTimeoutMillis(self, msec: float) -> None:  # noqa: N802
        if self.window_ms is not None:
            msec = min(msec, self.window_ms)
        super().setPacketTimeoutMillis(msec)

    def getCFlagBaud(self, baudrate: int) -> int:  # noqa: N802
        return baudrate if baudrate in SUPPORTED_BAUDS else -1

    def deadline_ms(self) -> float:
        return self.packet_start_time + self.packet_timeout

    def readPort(self, length: int) -> bytes:  # noqa: N802
        try:
            if self.ser.in_waiting == 0:
                remaining = (self.deadline_ms() - self.getCurrentTime()) / 1000.0
                if remaining > 0:
                    select.select([self.ser.fileno()], [], [], remaining)
            return self.ser.read(length)
        except _PORT_ERRORS as exc:
            raise PortLostError(f"port {self.port_name} is gone: {exc}") from None

    def writePort(self, packet: list[int]) -> int:  # noqa: N802
        try:
            return self.ser.write(bytes(packet))
        except _PORT_ERRORS as exc:
            raise PortLostError(f"port {self.port_name} is gone: {exc}") from None

    def clearPort(self) -> None:  # noqa: N802
        try:
            self.ser.reset_input_buffer()
        except _PORT_ERRORS as exc:
            raise PortLostError(f"port {self.port_name} is gone: {exc}") from None

    def send(self, packet: bytes, flush: bool = True) -> None:
        """Write a ready packet (no copy, no pyserial loop), first flushing what is waiting.

        ``flush=False`` for a packet that gets no reply (the next read flushes anyway).
        """
        try:
            if flush:
                self.ser.reset_input_buffer()
            fd = self.ser.fileno()
            sent = os.write(fd, packet)
            while sent < len(packet):  # a full output buffer: wait until it drains
                select.select([], [fd], [], 0.1)
                sent += os.write(fd, packet[sent:])
        except BlockingIOError:
            raise PortLostError(f"port {self.port_name} does not take data") from None
        except _PORT_ERRORS as exc:
            raise PortLostError(f"port {self.port_name} is gone: {exc}") from None

    def receive(self, header: bytes, length: int, deadline_ms: float,
                gap_ms: float | None = None) -> tuple[bytes, int]:
        """Bytes until a packet starting with ``header`` is ``length`` long, or the deadline.

        Blocks in ``select`` between arrivals (the SDK would spin on the port). With
        ``gap_ms``, a packet that has begun and then gets no byte for that long is
        taken as cut off (a Fast Sync Read reply stops where a servo is silent).

        Returns:
            (everything read, index of ``header`` in it or -1).
        """
        buf = b""
        try:
            fd = self.ser.fileno()
            while True:
                start = buf.find(header)
                if start >= 0 and len(buf) - start >= length:
                    return buf, start
                remaining = (deadline_ms - self.getCurrentTime()) * 1e-3
                if start >= 0 and gap_ms is not None:
                    remaining = min(remaining, gap_ms * 1e-3)
                if remaining <= 0 or not select.select([fd], [], [], remaining)[0]:
                    return buf, start
                try:
                    chunk = os.read(fd, 4096)
                except BlockingIOError:
                    continue
                if not chunk:
                    raise PortLostError(f"port {self.port_name} is gone (no data when ready)")
                buf += chunk
        except _PORT_ERRORS as exc:
            raise PortLostError(f"port {self.port_name} is gone: {exc}") from None


class StuffingPacketHandler(Protocol2PacketHandler):
    """Protocol 2.0 handler that sends the byte-stuffed instruction packet.

    It also computes the CRC two bytes per step from tables built once (the SDK
    rebuilds its table literal on every call), skips the stuffing pass when there is
    nothing to stuff, and keeps the last packet sent (:attr:`last_packet`) so callers
    can send it again without building it.
    """

    last_packet: bytes = b""

    def updateCRC(self, crc_accum: int, data_blk_ptr: list[int], data_blk_size: int) -> int:  # noqa: N802
        return crc16(bytes(data_blk_ptr[:data_blk_size]), crc_accum)

    def txPacket(self, port: PortHandler, txpacket: list[int]) -> int:  # noqa: N802
        if port.is_using:
            return COMM_PORT_BUSY
        port.is_using = True
        length = txpacket[PKT_LENGTH_L] | txpacket[PKT_LENGTH_H] << 8
        body = bytes(txpacket[PKT_RESERVED + 1 : length + 5])  # id, length, inst, params
        if body.find(b"\xff\xff\xfd") >= 0:
            packet = list(self.addStuffing(list(txpacket)))
        else:
            packet = list(txpacket[: length + 7])
        total = (packet[PKT_LENGTH_L] | packet[PKT_LENGTH_H] << 8) + 7
        if total > TXPACKET_MAX_LEN:
            port.is_using = False
            return COMM_TX_ERROR
        packet[PKT_HEADER0], packet[PKT_HEADER1], packet[PKT_HEADER2] = 0xFF, 0xFF, 0xFD
        packet[PKT_RESERVED] = 0x00
        crc = self.updateCRC(0, packet, total - 2)
        packet[total - 2], packet[total - 1] = crc & 0xFF, crc >> 8
        # The callers read the (unstuffed) instruction fields back from txpacket.
        txpacket[PKT_HEADER0:PKT_RESERVED + 1] = packet[PKT_HEADER0:PKT_RESERVED + 1]
        self.last_packet = bytes(packet[:total])
        port.clearPort()
        if port.writePort(packet[:total]) != total:
            port.is_using = False
            return COMM_TX_FAIL
        return COMM_SUCCESS


#: Start of a Fast Sync Read reply: header, reserved, broadcast id (then length, 0x55).
_FAST_REPLY_HEAD = bytes((0xFF, 0xFF, 0xFD, 0x00, 0xFE))
_STATUS = 0x55


class GroupStateRead(GroupSyncRead):
    """Sync Read / Fast Sync Read that keeps error bytes and names the missing servos.

    After :meth:`read`, :attr:`received` maps id -> data bytes, :attr:`errors`
    id -> status error byte, and :attr:`missing` lists the ids without a valid reply
    (in the order they were asked). A Fast Sync Read also leaves the reply packet in
    :attr:`reply`, whose first :attr:`n_valid` segments (``error, id, data, CRC``,
    :attr:`stride` bytes each from byte 8) are intact.
    """

    def __init__(
        self,
        port: DxlPort,
        ph: StuffingPacketHandler,
        address: int,
        length: int,
        ids: list[int],
        fast: bool,
        per_servo_delay_ms: float = 0.0,
    ) -> None:
        super().__init__(port, ph, address, length)
        for i in ids:
            self.addParam(i)
        self.ids = list(ids)
        self.fast = fast
        self.per_servo_delay_ms = per_servo_delay_ms
        n = len(ids)
        self.stride = length + 4
        self.reply_length = 8 + self.stride * n
        body = 1 + self.stride * n
        self._head = _FAST_REPLY_HEAD + bytes((body & 0xFF, body >> 8, _STATUS))
        self._id_bytes = bytes(ids)
        self._tx: bytes | None = None
        self.reply = b""
        self.n_valid = 0
        self.last_latency_ms = float("nan")
        self._received: dict[int, bytes] | None = {}
        self._errors: dict[int, int] = {}
        self._missing: list[int] = list(ids)

    # --- results ---------------------------------------------------------------------------
    def _unpack_reply(self) -> None:
        pkt, stride, size = self.reply, self.stride, self.data_length
        received, errors = {}, {}
        for k in range(self.n_valid):
            at = 8 + k * stride
            received[self.ids[k]] = pkt[at + 2 : at + 2 + size]
            errors[self.ids[k]] = pkt[at]
        self._received, self._errors = received, errors

    @property
    def received(self) -> dict[int, bytes]:
        """Data bytes (by id) of the servos that answered."""
        if self._received is None:
            self._unpack_reply()
        return self._received

    @property
    def errors(self) -> dict[int, int]:
        """Status error byte (by id; Alert bit 0x80) of the servos that answered."""
        if self._received is None:
            self._unpack_reply()
        return self._errors

    @property
    def missing(self) -> list[int]:
        """Ids without a valid reply, in the order asked."""
        return self.ids[self.n_valid :] if self.fast else self._missing

    # --- the transaction -------------------------------------------------------------------
    def read(self, while_waiting: Callable[[], None] | None = None) -> int:
        """One transaction; returns the SDK result (``COMM_SUCCESS`` when no id is missing).

        Args:
            while_waiting: Called once the instruction is sent, before the reply is read
                (work that would otherwise wait for the bus).
        """
        if not self.fast:
            return self._read_sync(while_waiting)
        port = self.port
        if self._tx is None:  # the SDK builds the instruction once; it is sent as is later
            result = self.fastSyncReadTxPacket()
            if result != COMM_SUCCESS:
                return result
            self._tx = self.ph.last_packet
        else:
            port.send(self._tx)
        sent = port.getCurrentTime()
        if while_waiting is not None:
            while_waiting()
        result = self._receive_reply(sent)
        if result == COMM_SUCCESS:
            self.last_latency_ms = port.getCurrentTime() - sent
        return result

    def read_again(self) -> int:
        """Listen once more, without sending, for the reply to the instruction just sent.

        For a Fast Sync Read whose reply was an earlier instruction's, late: the reply
        to this one is on its way behind it, and sending again would leave the host
        one reply behind for good. Returns the SDK result, as :meth:`read`.
        """
        return self._receive_reply(self.port.getCurrentTime())

    def _receive_reply(self, since_ms: float) -> int:
        """Take a Fast Sync Read reply arriving within the timeout from ``since_ms``."""
        port = self.port
        self.reply, self.n_valid, self._received = b"", 0, None
        # The servos answer back to back: a pause longer than the adapter's latency twice
        # over (plus 1 ms) after the reply began means the chain stopped there.
        buf, start = port.receive(self._head, self.reply_length, since_ms + self.capped_timeout_ms,
                                  2.0 * port.latency_ms + 1.0)
        port.is_using = False
        if start >= 0:
            self.reply = buf[start : start + self.reply_length]
            self.n_valid = self._intact_segments(self.reply)
        self.last_result = self.n_valid == len(self.ids)
        return COMM_SUCCESS if self.last_result else COMM_RX_TIMEOUT

    def _intact_segments(self, pkt: bytes) -> int:
        """How many leading segments of a Fast Sync Read reply are intact."""
        n, stride = len(self.ids), self.stride
        if (len(pkt) == self.reply_length and pkt[9::stride] == self._id_bytes
                and crc16_fixed(pkt[:-2]) == pkt[-2] | pkt[-1] << 8):
            return n
        # A cut-off or corrupted packet: the CRC after each segment runs over the whole
        # packet so far, so every segment before the damage can still be trusted.
        crc, at, k = crc16(pkt[:8]), 8, 0
        while k < n and at + stride <= len(pkt) and pkt[at + 1] == self.ids[k]:
            end = at + stride
            crc = crc16(pkt[at : end - 2], crc)
            if crc != pkt[end - 2] | pkt[end - 1] << 8:
                break
            crc = crc16(pkt[end - 2 : end], crc)
            k, at = k + 1, end
        return k

    def _read_sync(self, while_waiting: Callable[[], None] | None) -> int:
        self._received, self._errors, self._missing = {}, {}, list(self.ids)
        result = self.txPacket()
        if result != COMM_SUCCESS:
            return result
        if while_waiting is not None:
            while_waiting()
        self.port.packet_timeout = self.capped_timeout_ms
        return self.rxPacket()

    @property
    def timeout_ms(self) -> float:
        """How long the replies may take [ms]: their bytes, the return delays, latency, slack."""
        n, size = len(self.ids), self.data_length
        reply_bytes = 8 + (size + 4) * n if self.fast else (11 + size) * n
        port = self.port
        return (reply_bytes * port.tx_time_per_byte + n * self.per_servo_delay_ms
                + 2.0 * port.latency_ms + port.slack_ms)

    @property
    def capped_timeout_ms(self) -> float:
        """:attr:`timeout_ms`, at most the port's measured cap when it has one [ms]."""
        cap = self.port.cap_ms
        return self.timeout_ms if cap is None else min(self.timeout_ms, cap)

    def rxPacket(self) -> int:  # noqa: N802
        self.last_result = False
        pending = list(self.ids)
        deadline = self.port.deadline_ms()
        while pending:
            rx, result = self.ph.rxPacket(self.port, False)
            if result == COMM_SUCCESS:
                dxl_id = rx[PKT_ID]
                n = (rx[PKT_LENGTH_L] | rx[PKT_LENGTH_H] << 8) - 4
                if dxl_id in pending and n == self.data_length:
                    self._received[dxl_id] = bytes(rx[9 : 9 + n])
                    self._errors[dxl_id] = int(rx[8])
                    pending.remove(dxl_id)
                continue
            if self.port.getCurrentTime() >= deadline:
                break
        self._missing = pending
        self.last_result = not pending
        return COMM_SUCCESS if not pending else COMM_RX_TIMEOUT
