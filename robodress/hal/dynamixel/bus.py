"""A thin layer over dynamixel-sdk 4.1 that handles its known behaviour.

Subclasses, never patches, of the SDK's classes:

- :class:`DxlPort` (``PortHandler``): packet timeouts from the port's real latency
  instead of the 16 ms constant; waits on ``select`` instead of spinning while a
  reply is due; a monotonic clock; 4.5 Mbps accepted; a vanished port raises
  :class:`PortLostError`; broadcast ping waits only as long as asked.
- :class:`StuffingPacketHandler` (``Protocol2PacketHandler``): sends the byte-stuffed
  packet the SDK computes and then drops.
- :class:`GroupStateRead` (``GroupSyncRead``): keeps every servo's status error byte
  (the Alert bit), takes status packets in any order, and reports which ids are
  missing instead of returning 0 for them.

:class:`DynamixelBus` wraps the transactions the backend and the calibration
tools use; every one clears the SDK's ``is_using`` flag, which an exception
in the middle of a transaction would otherwise leave set for good.
"""

from __future__ import annotations

import logging
import os
import select
import termios
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import serial
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncRead,
    GroupSyncWrite,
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
from robodress.hal.dynamixel.registers import (
    ALERT_BIT,
    BAUD_RATES,
    ControlTable,
    Register,
    decode_status_error,
    model_numbers,
)
from robodress.hal.dynamixel.units import pack, unpack

log = logging.getLogger(__name__)

#: Line speeds the SDK accepts, plus the servos' 4.5 Mbps.
SUPPORTED_BAUDS = sorted(
    {9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1_000_000,
     1_152_000, 2_000_000, 2_500_000, 3_000_000, 3_500_000, 4_000_000, 4_500_000}
)


_PORT_ERRORS = (serial.SerialException, OSError, termios.error, TypeError)


class PortLostError(HardwareError):
    """The serial port disappeared (unplugged adapter, closed pty)."""


class BusError(HardwareError):
    """A transaction failed: no reply, a corrupt reply, or a servo error.

    Attributes:
        dxl_id: The servo (or None for a group transaction).
        result: The SDK's communication result (``COMM_*``).
        error: The status packet's error byte (0 when none was received).
    """

    def __init__(self, what: str, dxl_id: int | None, result: int, error: int = 0) -> None:
        self.dxl_id, self.result, self.error = dxl_id, result, error
        detail = Protocol2PacketHandler().getTxRxResult(result) if result != COMM_SUCCESS else ""
        if error & ~ALERT_BIT:
            detail = decode_status_error(error)
        who = f"servo {dxl_id}" if dxl_id is not None else "bus"
        super().__init__(f"{what} on {who} failed: {detail or result}")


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


class StuffingPacketHandler(Protocol2PacketHandler):
    """Protocol 2.0 handler that sends the byte-stuffed instruction packet."""

    def txPacket(self, port: PortHandler, txpacket: list[int]) -> int:  # noqa: N802
        if port.is_using:
            return COMM_PORT_BUSY
        port.is_using = True
        packet = list(self.addStuffing(list(txpacket)))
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


@dataclass(frozen=True)
class PingInfo:
    """A servo found on the bus."""

    dxl_id: int
    model_number: int
    firmware: int
    baud: int

    @property
    def model(self) -> str | None:
        """Model name, or None when the SDK has no table for the number."""
        return model_numbers().get(self.model_number)


class DynamixelBus:
    """The serial bus: transactions with retries, scans and the group read/write of a cycle.

    Args:
        port: Device path (``/dev/serial/by-id/...`` recommended) or a pty.
        baud: Line speed [bit/s].
        latency_ms: The adapter's latency [ms]; None reads the FTDI latency timer (1 ms
            when the port has none).
        slack_ms: Added to every packet timeout [ms].
        retries: Extra attempts of a unicast transaction that got no valid reply.
    """

    def __init__(
        self,
        port: str,
        baud: int = 1_000_000,
        latency_ms: float | None = None,
        slack_ms: float = 1.0,
        retries: int = 2,
    ) -> None:
        if latency_ms is None:
            latency_ms = detect_latency_ms(port)
            if latency_ms is not None and latency_ms > 2:
                log.warning("%s: FTDI latency timer is %g ms; set it to 1 ms for fast cycles",
                            port, latency_ms)
            latency_ms = 1.0 if latency_ms is None else latency_ms
        self.port = DxlPort(port, latency_ms, slack_ms)
        self.ph = StuffingPacketHandler()
        self.baud = baud
        self.retries = retries
        self.return_delay_s = 500e-6
        self.alerts: set[int] = set()

    # --- lifecycle -----------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return bool(self.port.is_open)

    def open(self) -> DynamixelBus:
        if self.is_open:
            return self
        try:
            self.port.openPort()
        except (serial.SerialException, OSError) as exc:
            raise PortLostError(f"cannot open {self.port.port_name}: {exc}") from None
        self.set_line_speed(self.baud)
        return self

    def close(self) -> None:
        if self.is_open:
            try:
                self.port.closePort()
            except (serial.SerialException, OSError):
                self.port.is_open = False

    def __enter__(self) -> DynamixelBus:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_line_speed(self, baud: int) -> None:
        """Host-side line speed [bit/s] (4.5 Mbps included)."""
        if baud not in SUPPORTED_BAUDS:
            raise HardwareError(f"baud {baud} is not supported (valid: {SUPPORTED_BAUDS})")
        try:
            ok = self.port.setBaudRate(baud)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortLostError(f"cannot set {baud} baud on {self.port.port_name}: {exc}") from None
        if not ok:
            raise HardwareError(f"the port refused {baud} baud")
        self.baud = baud

    @contextmanager
    def _transaction(self) -> Iterator[None]:
        if not self.is_open:
            raise HardwareError(f"the bus on {self.port.port_name} is not open")
        self.port.is_using = False  # a transaction cut short by an exception leaves it set
        try:
            yield
        finally:
            self.port.is_using = False

    def _retry(self, what: str, dxl_id: int, fn):  # noqa: ANN001, ANN202
        result, error, value = COMM_RX_TIMEOUT, 0, None
        for _ in range(self.retries + 1):
            with self._transaction():
                value, result, error = fn()
            if result == COMM_SUCCESS:
                if error & ALERT_BIT:
                    self.alerts.add(dxl_id)
                if error & ~ALERT_BIT:
                    raise BusError(what, dxl_id, result, error)
                return value
        raise BusError(what, dxl_id, result, error)

    # --- unicast -----------------------------------------------------------------------
    def ping(self, dxl_id: int) -> PingInfo | None:
        """Ping one id: model number and firmware, or None when nothing answers."""
        try:
            number = self._retry("ping", dxl_id, lambda: self.ph.ping(self.port, dxl_id))
        except BusError as exc:
            if exc.result != COMM_SUCCESS:
                return None
            raise
        firmware = self.read_bytes(dxl_id, 6, 1)[0]
        return PingInfo(dxl_id, int(number), int(firmware), self.baud)

    def probe(self, dxl_id: int) -> bool:
        """One ping without retries: does ``dxl_id`` answer at all?"""
        with self._transaction():
            _, result, _ = self.ph.ping(self.port, dxl_id)
        return result == COMM_SUCCESS

    def read_bytes(self, dxl_id: int, address: int, length: int) -> bytes:
        """Read raw bytes."""
        def fn():  # noqa: ANN202
            data, result, error = self.ph.readTxRx(self.port, dxl_id, address, length)
            return bytes(data), result, error

        data = self._retry(f"read {length} B at {address}", dxl_id, fn)
        if len(data) != length:
            raise BusError(f"read at {address}", dxl_id, COMM_RX_TIMEOUT)
        return data

    def write_bytes(self, dxl_id: int, address: int, data: bytes | list[int]) -> None:
        """Write raw bytes and wait for the status packet."""
        payload = list(data)

        def fn():  # noqa: ANN202
            result, error = self.ph.writeTxRx(self.port, dxl_id, address, len(payload), payload)
            return None, result, error

        self._retry(f"write at {address}", dxl_id, fn)

    def read(self, dxl_id: int, table: ControlTable, register: Register | str) -> int:
        """Read a register (signed where the item is)."""
        spec = table.spec(register)
        return unpack(self.read_bytes(dxl_id, spec.address, spec.size), spec.signed)

    def write(self, dxl_id: int, table: ControlTable, register: Register | str, value: int) -> None:
        """Write a register (EEPROM items need torque off: Access Error 7 otherwise)."""
        spec = table.spec(register)
        self.write_bytes(dxl_id, spec.address, pack(int(value), spec.size))

    def reboot(self, dxl_id: int) -> None:
        """Reboot a servo (clears Hardware Error Status; RAM returns to power-on values)."""
        self._retry("reboot", dxl_id, lambda: (None, *self.ph.reboot(self.port, dxl_id)))

    # --- group -------------------------------------------------------------------------
    def sync_write(self, address: int, size: int, values: dict[int, int]) -> None:
        """One Sync Write of ``size``-byte ``values`` (id -> value); no reply."""
        gsw = GroupSyncWrite(self.port, self.ph, address, size)
        for dxl_id, v in values.items():
            gsw.addParam(dxl_id, pack(int(v), size))
        with self._transaction():
            result = gsw.txPacket()
        if result != COMM_SUCCESS:
            raise BusError("sync write", None, result)

    def group_reader(self, address: int, length: int, ids: list[int], fast: bool) -> GroupStateRead:
        """A reusable (Fast) Sync Read of ``length`` bytes at ``address`` from ``ids``."""
        delay_ms = self.return_delay_s * 1000.0
        return GroupStateRead(self.port, self.ph, address, length, ids, fast, delay_ms)

    def group_read(self, reader: GroupStateRead) -> int:
        """Run ``reader`` once inside a clean transaction; returns the SDK result."""
        with self._transaction():
            return reader.read()

    # --- scanning and setup (calibration tools) ------------------------------------------
    def broadcast_ping(self, max_id: int = 252) -> dict[int, PingInfo]:
        """Every servo answering a broadcast ping, waiting only as long as ``max_id`` needs."""
        self.port.window_ms = 14 * max_id * self.port.tx_time_per_byte + 3.0 * max_id + 2.0 * (
            self.port.latency_ms + self.port.slack_ms)
        try:
            with self._transaction():
                found, result = self.ph.broadcastPing(self.port)
        finally:
            self.port.window_ms = None
        return {i: PingInfo(i, int(m), int(fw), self.baud) for i, (m, fw) in found.items()}

    def scan(self, bauds: list[int] | None = None, max_id: int = 252) -> list[PingInfo]:
        """Servos found at each line speed (the bus is left at its original speed)."""
        original = self.baud
        found: list[PingInfo] = []
        try:
            for baud in bauds or list(BAUD_RATES.values()):
                self.set_line_speed(baud)
                found.extend(self.broadcast_ping(max_id).values())
        finally:
            self.set_line_speed(original)
        return found

    def read_model(self, dxl_id: int) -> PingInfo:
        """Model number and firmware of a servo.

        Raises:
            BusError: Nothing answers at ``dxl_id``.
        """
        info = self.ping(dxl_id)
        if info is None:
            raise BusError("ping", dxl_id, COMM_RX_TIMEOUT)
        return info

    def set_id(self, dxl_id: int, new_id: int, table: ControlTable) -> None:
        """Change a servo's id (EEPROM: torque is switched off first)."""
        if not 0 <= new_id <= 252:
            raise HardwareError(f"id must be in 0..252, got {new_id}")
        if self.ping(new_id) is not None:
            raise HardwareError(f"id {new_id} is already taken on the bus")
        self.write(dxl_id, table, Register.TORQUE_ENABLE, 0)
        self.write(dxl_id, table, Register.ID, new_id)

    def set_servo_baud(self, dxl_id: int, baud: int, table: ControlTable) -> None:
        """Change a servo's Baud Rate register (the host keeps its own speed)."""
        codes = {v: k for k, v in BAUD_RATES.items()}
        if baud not in codes:
            raise HardwareError(f"a servo cannot run at {baud} baud (valid: {sorted(codes)})")
        self.write(dxl_id, table, Register.TORQUE_ENABLE, 0)
        self.write(dxl_id, table, Register.BAUD_RATE, codes[baud])

    def read_positions(self, ids: list[int], tables: dict[int, ControlTable],
                       torque_off: bool = True) -> dict[int, int]:
        """Present Position [ticks] of each servo, switching torque off first by default."""
        out = {}
        for i in ids:
            if torque_off:
                self.write(i, tables[i], Register.TORQUE_ENABLE, 0)
            out[i] = self.read(i, tables[i], Register.PRESENT_POSITION)
        return out
