"""Subclasses of dynamixel-sdk 4.1's classes that handle its known behaviour (never patches).

- :class:`DxlPort` (``PortHandler``): packet timeouts from the port's real latency
  instead of the 16 ms constant; waits on ``select`` instead of spinning while a
  reply is due; a monotonic clock; 4.5 Mbps accepted; a vanished port raises
  :class:`PortLostError`; broadcast ping waits only as long as asked.
- :class:`StuffingPacketHandler` (``Protocol2PacketHandler``): sends the byte-stuffed
  packet the SDK computes and then drops.
- :class:`GroupStateRead` (``GroupSyncRead``): keeps every servo's status error byte
  (the Alert bit), takes status packets in any order, and reports which ids are
  missing instead of returning 0 for them.
"""

from __future__ import annotations

import os
import select
import termios
import time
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
    """

    def __init__(self, port_name: str, latency_ms: float = 1.0, slack_ms: float = 1.0) -> None:
        super().__init__(port_name)
        self.latency_ms = latency_ms
        self.slack_ms = slack_ms
        self.window_ms: float | None = None

    def getCurrentTime(self) -> float:  # noqa: N802 - SDK name
        return time.monotonic() * 1000.0

    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = (
            self.tx_time_per_byte * packet_length + 2.0 * self.latency_ms + self.slack_ms
        )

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


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


class StuffingPacketHandler(Protocol2PacketHandler):
    """Protocol 2.0 handler that sends the byte-stuffed instruction packet.

    It also computes the CRC from a table built once (the SDK rebuilds its table
    literal on every call) and skips the stuffing pass when there is nothing to stuff.
    """

    def updateCRC(self, crc_accum: int, data_blk_ptr: list[int], data_blk_size: int) -> int:  # noqa: N802
        table = _CRC_TABLE
        for b in data_blk_ptr[:data_blk_size]:
            crc_accum = ((crc_accum << 8) ^ table[((crc_accum >> 8) ^ b) & 0xFF]) & 0xFFFF
        return crc_accum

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
        port.clearPort()
        if port.writePort(packet[:total]) != total:
            port.is_using = False
            return COMM_TX_FAIL
        return COMM_SUCCESS


class GroupStateRead(GroupSyncRead):
    """Sync Read / Fast Sync Read that keeps error bytes and names the missing servos.

    After :meth:`read`, :attr:`received` maps id -> data bytes, :attr:`errors`
    id -> status error byte, and :attr:`missing` lists the ids without a valid reply
    (in the order they were asked).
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
        self.received: dict[int, bytes] = {}
        self.errors: dict[int, int] = {}
        self.missing: list[int] = list(ids)

    def read(self) -> int:
        """One transaction; returns the SDK result (``COMM_SUCCESS`` when no id is missing)."""
        self.received, self.errors, self.missing = {}, {}, list(self.ids)
        result = self.fastSyncReadTxPacket() if self.fast else self.txPacket()
        if result != COMM_SUCCESS:
            return result
        self.port.packet_timeout = self.timeout_ms
        return self.fastSyncReadRxPacket() if self.fast else self.rxPacket()

    @property
    def timeout_ms(self) -> float:
        """How long the replies may take [ms]: their bytes, the return delays, latency, slack."""
        n, size = len(self.ids), self.data_length
        reply_bytes = 8 + (size + 4) * n if self.fast else (11 + size) * n
        port = self.port
        return (reply_bytes * port.tx_time_per_byte + n * self.per_servo_delay_ms
                + 2.0 * port.latency_ms + port.slack_ms)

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
                    self._keep(dxl_id, rx[8], rx[9 : 9 + n])
                    pending.remove(dxl_id)
                continue
            if self.port.getCurrentTime() >= deadline:
                break
        return self._finish(pending)

    def fastSyncReadRxPacket(self) -> int:  # noqa: N802
        self.last_result = False
        rx, result = self.ph.rxPacket(self.port, True)
        n, idx = self.data_length, 8
        pending = list(self.ids)
        for expected in self.ids:
            seg_end = idx + n + 4
            if len(rx) < seg_end or rx[idx + 1] != expected:
                break
            if result != COMM_SUCCESS:  # a cut-off packet: trust only segments whose CRC holds
                crc = rx[seg_end - 2] | rx[seg_end - 1] << 8
                if self.ph.updateCRC(0, rx, seg_end - 2) != crc:
                    break
            self._keep(expected, rx[idx], rx[idx + 2 : idx + 2 + n])
            pending.remove(expected)
            idx = seg_end
        return self._finish(pending)

    def _keep(self, dxl_id: int, error: int, data: list[int]) -> None:
        self.received[dxl_id] = bytes(data)
        self.errors[dxl_id] = int(error)
        self.data_dict[dxl_id] = bytearray(data)

    def _finish(self, pending: list[int]) -> int:
        self.missing = pending
        self.last_result = not pending
        return COMM_SUCCESS if not pending else COMM_RX_TIMEOUT
