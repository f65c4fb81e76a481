"""The server side of the emulated bus: a servo chain answering on a pseudo-terminal.

The host's line speed is the one it set with termios on the pty (read back with
``TCGETS2``), so a servo configured for another baud rate does not hear it. The
server runs in a thread or in its own process (:func:`serve_process`, started by
:class:`~robodress.hal.dynamixel.emulator.handle.Emulator`); control commands
(fault injection, inspection) arrive by name and run under the chain's lock.
"""

from __future__ import annotations

import array
import fcntl
import logging
import os
import pty
import select
import threading
import time
import tty
from dataclasses import asdict, dataclass
from multiprocessing.connection import Connection

from robodress.errors import HardwareError
from robodress.hal.dynamixel.emulator import protocol as p
from robodress.hal.dynamixel.emulator.chain import FaultConfig, ServoChain
from robodress.hal.dynamixel.emulator.protocol import Instruction, InstructionParser
from robodress.hal.dynamixel.emulator.servo import ServoSpec

log = logging.getLogger(__name__)

_TCGETS2 = 0x802C542A
#: [s] The serving loop wakes at least this often, so a late wake-up shows.
LISTEN_S = 0.01
#: [s] A wake-up later than its timeout by more than this means the process was kept
#: from running (see :func:`unobserved_time`).
LATE_SLACK_S = 0.005


def unobserved_time(waited: float, timeout: float, packets_waiting: bool) -> float:
    """How long the emulator could not hear a host that was talking [s].

    ``select`` was given ``timeout`` and returned after ``waited``. Returning later
    than the timeout (beyond ``LATE_SLACK_S``) means the process was kept from running.
    If packets were waiting when it ran again, they came during that time and a real
    servo would have heard them then: the lateness is not host silence. Without packets
    waiting the host was silent all along, and nothing is credited.
    """
    if not packets_waiting:
        return 0.0
    return max(0.0, waited - timeout - LATE_SLACK_S)


def _answering(ins: Instruction, n_servos: int) -> int:
    """How many servos answer ``ins`` (each adds its Return Delay Time)."""
    if ins.dxl_id != p.BROADCAST_ID:
        return 1
    if ins.instruction in (p.SYNC_READ, p.FAST_SYNC_READ):
        return max(0, len(ins.params) - 4)
    if ins.instruction == p.BULK_READ:
        return len(ins.params) // 5
    return n_servos


def pty_speed(fd: int) -> int:
    """The line speed [bit/s] the host set on the pty (``struct termios2`` c_ospeed)."""
    buf = array.array("i", [0] * 16)
    fcntl.ioctl(fd, _TCGETS2, buf)
    return int(buf[10])


@dataclass
class EmulatorOptions:
    """Options of an emulated bus.

    Attributes:
        seed: Seed of the fault generator.
        realtime: Pace the bus like a half-duplex wire at the pty's baud rate: an
            instruction occupies the wire for its bytes (after whatever is still on it),
            each answering servo waits its Return Delay Time, and a reply is written
            when its last byte would have arrived.
        boot_time: How long a rebooted servo stays silent [s].
        log_goals: Record every Goal Position write (time, ticks) per servo.
    """

    seed: int = 0
    realtime: bool = False
    boot_time: float = 0.0
    log_goals: bool = True


class _Control:
    """What the test side may do to a running chain (called by name)."""

    def __init__(self, server: BusServer) -> None:
        self._s = server

    @property
    def _chain(self) -> ServoChain:
        return self._s.chain

    def _servo(self, dxl_id: int):  # noqa: ANN202
        try:
            return self._chain.servos[dxl_id]
        except KeyError:
            raise HardwareError(f"the emulator has no servo {dxl_id}") from None

    def set_faults(self, drop_rate: float = 0.0, corrupt_rate: float = 0.0) -> None:
        self._chain.faults = FaultConfig(drop_rate, corrupt_rate)

    def set_reply_delay(self, seconds: float) -> None:
        if not 0.0 <= seconds < 1.0:
            raise HardwareError(f"reply delay must be in [0, 1) s, got {seconds}")
        self._s.reply_delay_s = seconds

    def silence(self, dxl_id: int, silent: bool = True) -> float:
        self._servo(dxl_id).silent = silent
        return time.monotonic()

    def hardware_error(self, dxl_id: int, kind: str) -> float:
        now = time.monotonic()
        s = self._servo(dxl_id)
        s.update(now)
        s.raise_hardware_error(kind)
        return now

    def get(self, dxl_id: int, register: str) -> int:
        s = self._servo(dxl_id)
        s.update(time.monotonic())
        return s.get(register)

    def force(self, dxl_id: int, register: str, value: int) -> None:
        """Set a register bypassing the access rules (e.g. a temperature)."""
        s = self._servo(dxl_id)
        s.update(time.monotonic())
        s._set(register, value)  # noqa: SLF001 - the emulator's own back door

    def set_firmware(self, dxl_id: int, firmware: int) -> None:
        s = self._servo(dxl_id)
        s.spec.firmware = firmware
        s._set("Firmware Version", firmware)  # noqa: SLF001

    def goal_log(self, clear: bool = True) -> dict[int, list[tuple[float, int]]]:
        out: dict[int, list[tuple[float, int]]] = {}
        for s in self._chain.every_servo:  # servos sharing an id share its list
            out.setdefault(s.dxl_id, []).extend((g.t, g.ticks) for g in s.goal_log)
            if clear:
                s.goal_log.clear()
        return out

    def torque_log(self, clear: bool = True) -> dict[int, list[tuple[float, int]]]:
        out: dict[int, list[tuple[float, int]]] = {}
        for s in self._chain.every_servo:
            out.setdefault(s.dxl_id, []).extend(s.torque_log)
            if clear:
                s.torque_log.clear()
        return out

    def stats(self) -> dict[str, int]:
        return asdict(self._chain.stats)

    def hold_next_reply(self, count: int = 1) -> None:
        self._chain.hold_next += count

    def drop_next_replies(self, count: int = 1) -> None:
        self._chain.drop_next += count

    def ids(self) -> list[int]:
        return sorted(self._chain.servos)

    def set_boot_time(self, seconds: float) -> None:
        self._chain.boot_time = seconds

    def vanish(self) -> None:
        self._s.vanish_requested = True
        self._s.wake()

    def schedule(self, at: float, name: str, *args: object) -> None:
        if name not in ("hardware_error", "silence", "set_faults", "force"):
            raise HardwareError(f"cannot schedule {name!r}")
        self._s.scheduled.append((at, name, args))
        self._s.scheduled.sort(key=lambda e: e[0])
        self._s.wake()

    def fired(self) -> list[tuple[str, tuple, float]]:
        return list(self._s.fired)


class BusServer:
    def __init__(self, specs: list[ServoSpec], options: EmulatorOptions) -> None:
        self.options = options
        self.chain = ServoChain.build(specs, time.monotonic(), options.seed)
        self.chain.boot_time = options.boot_time
        for s in self.chain.every_servo:
            s.log_goals = options.log_goals
        self.control = _Control(self)
        self.lock = threading.Lock()
        self.master, self.slave = pty.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.io_lock = threading.Lock()
        self.port = os.ttyname(self.slave)
        self._parser = InstructionParser()
        self._wake_r, self._wake_w = os.pipe()
        self._running = True
        self.vanish_requested = False
        #: Credit late wake-ups to the Bus Watchdogs (:func:`unobserved_time`). Only in
        #: a process of its own: in the host's process, a host holding the GIL also
        #: stalls the emulator, and that silence is real.
        self.credit_late_wakeups = False
        self._wire_free = 0.0
        #: [s] Every reply comes this much later (a slower adapter, a loaded host);
        #: the servos go on answering meanwhile, so replies do not queue up.
        self.reply_delay_s = 0.0
        self._delayed: list[tuple[float, bytes]] = []
        self.scheduled: list[tuple[float, str, tuple]] = []
        self.fired: list[tuple[str, tuple, float]] = []

    def wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except OSError:  # the loop has already ended and closed its pipe
            pass

    def drain(self, wait: float = 0.005) -> None:
        """Handle every byte the host has sent so far (waits ``wait`` [s] for the first)."""
        with self.io_lock:
            timeout = wait
            while self.master >= 0 and select.select([self.master], [], [], timeout)[0]:
                self._read_and_answer()
                timeout = 0.0

    def call(self, name: str, args: tuple, kwargs: dict) -> object:
        if name == "sync":
            self.drain()
            return None
        if name.startswith("_") or not hasattr(self.control, name):
            raise HardwareError(f"unknown emulator command {name!r}")
        with self.lock:
            return getattr(self.control, name)(*args, **kwargs)

    def close_pty(self) -> None:
        for fd in (self.master, self.slave):
            if fd >= 0:
                os.close(fd)
        self.master = self.slave = -1

    def stop(self) -> None:
        self._running = False
        self.wake()

    def serve(self, conn: Connection | None = None) -> None:
        """Answer packets until :meth:`stop` (or the control pipe closes)."""
        try:
            while self._running:
                fds = [self._wake_r] + ([self.master] if self.master >= 0 else [])
                if conn is not None:
                    fds.append(conn.fileno())
                timeout = LISTEN_S if self.credit_late_wakeups else 0.5
                if self.scheduled:
                    timeout = min(timeout, max(0.0, self.scheduled[0][0] - time.monotonic()))
                if self._delayed:
                    timeout = min(timeout, max(0.0, self._delayed[0][0] - time.monotonic()))
                t_call = time.monotonic()
                ready, _, _ = select.select(fds, [], [], timeout)
                if self.credit_late_wakeups:
                    waiting = self.master >= 0 and self.master in ready
                    late = unobserved_time(time.monotonic() - t_call, timeout, waiting)
                    if late > 0:
                        with self.lock:
                            self.chain.unobserved(late, t_call)
                self._run_due()
                self._write_delayed()
                if self._wake_r in ready:
                    os.read(self._wake_r, 64)
                if self.vanish_requested:
                    self.close_pty()
                    self.vanish_requested = False
                    continue
                if self.master >= 0 and self.master in ready:
                    self._on_bytes()
                if conn is not None and conn.fileno() in ready:
                    if not self._on_control(conn):
                        break
        finally:
            self.close_pty()
            os.close(self._wake_r)
            os.close(self._wake_w)

    def _run_due(self) -> None:
        while self.scheduled and self.scheduled[0][0] <= time.monotonic():
            _, name, args = self.scheduled.pop(0)
            with self.lock:
                getattr(self.control, name)(*args)
            self.fired.append((name, args, time.monotonic()))

    def _write_delayed(self) -> None:
        """Write the delayed replies that are due (see ``reply_delay_s``)."""
        now = time.monotonic()
        while self._delayed and self._delayed[0][0] <= now:
            _, reply = self._delayed.pop(0)
            if self.master >= 0:
                os.write(self.master, reply)

    def _on_bytes(self) -> None:
        with self.io_lock:
            self._read_and_answer()

    def _read_and_answer(self) -> None:
        try:
            data = os.read(self.master, 4096)
        except OSError:  # nothing left (another reader took it) or the pty is closing
            return
        packets = self._parser.feed(data)
        if not packets:
            return
        baud = pty_speed(self.master)
        for ins in packets:
            now = time.monotonic()
            with self.lock:
                try:
                    reply = self.chain.handle(ins, baud, now)
                except (IndexError, KeyError, ValueError) as exc:  # a malformed packet
                    log.warning("emulator: packet 0x%02x ignored: %s", ins.instruction, exc)
                    continue
            if self.options.realtime:
                self._pace(ins, reply, baud, now)
            if reply and self.reply_delay_s:
                self._delayed.append((time.monotonic() + self.reply_delay_s, reply))
                self.wake()
                continue
            if reply and self.master >= 0:
                os.write(self.master, reply)

    def _pace(self, ins: Instruction, reply: bytes, baud: int, now: float) -> None:
        """Sleep until ``reply`` would be complete on a wire at ``baud`` [bit/s]."""
        byte_s = 10.0 / baud
        end = max(now, self._wire_free) + (10 + len(ins.params)) * byte_s
        if reply:
            delay = next(iter(self.chain.servos.values())).return_delay_s
            end += _answering(ins, len(self.chain.servos)) * delay + len(reply) * byte_s
            wait = end - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        self._wire_free = end

    def _on_control(self, conn: Connection) -> bool:
        try:
            name, args, kwargs = conn.recv()
        except EOFError:
            return False
        if name == "__stop__":
            conn.send(("ok", None))
            return False
        try:
            conn.send(("ok", self.call(name, args, kwargs)))
        except HardwareError as exc:
            conn.send(("error", str(exc)))
        return True


def serve_process(fd: int) -> None:
    """Entry point of the emulator process: specs and options arrive on the pipe ``fd``.

    The process asks for a higher scheduling priority where it may (root): the servos
    it stands for run on their own chips and are never kept waiting by the host's work.
    """
    try:
        os.nice(-10)
    except OSError:  # not permitted: the Bus Watchdog's credit for late wake-ups remains
        pass
    conn = Connection(fd)
    specs, options = conn.recv()
    server = BusServer(specs, options)
    server.credit_late_wakeups = True
    conn.send(server.port)
    server.serve(conn)
