"""The serial bus over dynamixel-sdk 4.1: transactions with retries, scans, setup helpers.

The SDK's known behaviour is handled by the subclasses in
:mod:`~robodress.hal.dynamixel.sdk_layer`; :class:`DynamixelBus` wraps the
transactions the backend and the calibration tools use, and every one clears the
SDK's ``is_using`` flag, which an exception in the middle of a transaction would
otherwise leave set for good.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import serial
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncWrite,
    Protocol2PacketHandler,
)

from robodress.errors import HardwareError
from robodress.hal.dynamixel.goal_write import GoalSyncWrite
from robodress.hal.dynamixel.registers import (
    ALERT_BIT,
    BAUD_RATES,
    ControlTable,
    Register,
    decode_status_error,
    model_numbers,
)
from robodress.hal.dynamixel.sdk_layer import (
    SUPPORTED_BAUDS,
    DxlPort,
    GroupStateRead,
    PortLostError,
    StuffingPacketHandler,
    detect_latency_ms,
)
from robodress.hal.dynamixel.units import pack, unpack

__all__ = [
    "SUPPORTED_BAUDS",
    "BusError",
    "DxlPort",
    "DynamixelBus",
    "GoalSyncWrite",
    "GroupStateRead",
    "PingInfo",
    "PortLostError",
    "StuffingPacketHandler",
    "detect_latency_ms",
]

log = logging.getLogger(__name__)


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
        self._writers: dict[tuple[int, int], GroupSyncWrite] = {}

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
        for attempt in range(self.retries + 1):
            if attempt:  # let a late reply to the last attempt land, so the next one flushes it
                time.sleep(1e-3 * (self.port.latency_ms + self.port.slack_ms))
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
        return self.ping_status(dxl_id) is not None

    def ping_status(self, dxl_id: int) -> int | None:
        """One ping without retries: the status error byte (Alert bit 0x80), None if no reply."""
        with self._transaction():
            _, result, error = self.ph.ping(self.port, dxl_id)
        return int(error) if result == COMM_SUCCESS else None

    def read_once(self, dxl_id: int, address: int, length: int) -> bytes | None:
        """One Read without retries: the bytes, or None when no valid reply came."""
        with self._transaction():
            data, result, _ = self.ph.readTxRx(self.port, dxl_id, address, length)
        return bytes(data) if result == COMM_SUCCESS and len(data) == length else None

    def read_bytes(self, dxl_id: int, address: int, length: int) -> bytes:
        """Read raw bytes."""
        def fn():  # noqa: ANN202
            data, result, error = self.ph.readTxRx(self.port, dxl_id, address, length)
            if result == COMM_SUCCESS and len(data) != length:  # a late reply to another read
                result = COMM_RX_CORRUPT
            return bytes(data), result, error

        return self._retry(f"read {length} B at {address}", dxl_id, fn)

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
        gsw = self._writers.get((address, size))
        if gsw is None or set(gsw.data_dict) != set(values):
            gsw = GroupSyncWrite(self.port, self.ph, address, size)
            self._writers[(address, size)] = gsw
            for dxl_id, v in values.items():
                gsw.addParam(dxl_id, pack(int(v), size))
        else:
            for dxl_id, v in values.items():
                gsw.changeParam(dxl_id, pack(int(v), size))
        with self._transaction():
            result = gsw.txPacket()
        if result != COMM_SUCCESS:
            raise BusError("sync write", None, result)

    def goal_writer(self, address: int, size: int, ids: list[int]) -> GoalSyncWrite:
        """A reusable Sync Write of one ``size``-byte value per servo of ``ids``."""
        return GoalSyncWrite(self.port, self.ph, address, size, ids)

    def write_values(self, writer: GoalSyncWrite, values: np.ndarray) -> None:
        """Send ``values`` (shape (n,), in the writer's id order) with ``writer``; no reply."""
        if not self.is_open:
            raise HardwareError(f"the bus on {self.port.port_name} is not open")
        self.port.is_using = False  # as in _transaction, without the context manager's cost
        try:
            result = writer.write(values)
        finally:
            self.port.is_using = False
        if result != COMM_SUCCESS:
            raise BusError("sync write", None, result)

    def group_reader(self, address: int, length: int, ids: list[int], fast: bool) -> GroupStateRead:
        """A reusable (Fast) Sync Read of ``length`` bytes at ``address`` from ``ids``."""
        delay_ms = self.return_delay_s * 1000.0
        return GroupStateRead(self.port, self.ph, address, length, ids, fast, delay_ms)

    def group_read(self, reader: GroupStateRead,
                   while_waiting: Callable[[], None] | None = None) -> int:
        """Run ``reader`` once inside a clean transaction; returns the SDK result.

        ``while_waiting`` runs once the instruction is out, before the reply is read.
        """
        if not self.is_open:
            raise HardwareError(f"the bus on {self.port.port_name} is not open")
        self.port.is_using = False  # as in _transaction, without the context manager's cost
        try:
            return reader.read(while_waiting)
        finally:
            self.port.is_using = False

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
