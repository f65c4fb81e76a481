"""The handle of an emulated Protocol 2.0 bus: start it, point the SDK at its pty, inject faults.

The unmodified dynamixel-sdk opens :attr:`Emulator.port` (``/dev/pts/N``) as its
serial port. Run the emulator in a separate process (``mode="process"``) when
timing matters: the SDK busy-polls the port and would share the GIL with an
emulator thread. In process mode the control methods are forwarded over a pipe.
"""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
import threading
from multiprocessing.connection import Connection
from types import TracebackType

from robodress.errors import HardwareError
from robodress.hal.dynamixel.emulator.server import BusServer, EmulatorOptions
from robodress.hal.dynamixel.emulator.servo import ServoSpec

log = logging.getLogger(__name__)


class Emulator:
    """An emulated Protocol 2.0 servo chain on a pty (see the module docstring).

    Args:
        specs: The servos.
        mode: ``"thread"`` (in this process) or ``"process"`` (its own process).
        options: Emulator options.

    Use as a context manager, or call :meth:`start` and :meth:`stop`.
    """

    def __init__(
        self,
        specs: list[ServoSpec],
        mode: str = "process",
        options: EmulatorOptions | None = None,
    ) -> None:
        if mode not in ("thread", "process"):
            raise ValueError(f"mode must be 'thread' or 'process', got {mode!r}")
        self.specs = specs
        self.mode = mode
        self.options = options or EmulatorOptions()
        self.port = ""
        self._server: BusServer | None = None
        self._thread: threading.Thread | None = None
        self._proc: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._call_lock = threading.Lock()  # one request at a time on the pipe

    def start(self) -> Emulator:
        if self.mode == "thread":
            self._server = BusServer(self.specs, self.options)
            self.port = self._server.port
            self._thread = threading.Thread(target=self._server.serve, daemon=True,
                                            name="dynamixel-emulator")
            self._thread.start()
        else:
            ours, theirs = socket.socketpair()
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "robodress.hal.dynamixel.emulator", str(theirs.fileno())],
                pass_fds=[theirs.fileno()],
            )
            theirs.close()
            self._conn = Connection(ours.detach())
            self._conn.send((self.specs, self.options))
            if not self._conn.poll(30.0):
                self._proc.kill()
                raise HardwareError("the emulator process did not start")
            self.port = self._conn.recv()
        log.debug("emulated bus on %s (%s)", self.port, self.mode)
        return self

    def stop(self) -> None:
        """Stop serving and remove the pty (idempotent)."""
        if self._server is not None:
            self._server.stop()
            if self._thread is not None:
                self._thread.join(timeout=5)
            self._server = None
        if self._proc is not None:
            try:
                self._conn.send(("__stop__", (), {}))
                self._conn.poll(5.0)
            except (BrokenPipeError, OSError):
                pass
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self._conn.close()
            self._proc = None

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def call(self, name: str, *args: object, **kwargs: object) -> object:
        """Run a control command (see the methods below) in the emulator."""
        if self._server is not None:
            return self._server.call(name, args, kwargs)
        if self._conn is None:
            raise HardwareError("the emulator is not running")
        with self._call_lock:
            self._conn.send((name, args, kwargs))
            status, value = self._conn.recv()
        if status == "error":
            raise HardwareError(str(value))
        return value

    # --- control commands ----------------------------------------------------------------
    def set_faults(self, drop_rate: float = 0.0, corrupt_rate: float = 0.0) -> None:
        """Drop / corrupt each reply with these probabilities."""
        self.call("set_faults", drop_rate, corrupt_rate)

    def set_reply_delay(self, seconds: float) -> None:
        """Delay every reply by ``seconds`` from now on (a slower adapter or host)."""
        self.call("set_reply_delay", seconds)

    def silence(self, dxl_id: int, silent: bool = True) -> float:
        """Make a servo stop (or resume) answering; returns the time [s, monotonic]."""
        return float(self.call("silence", dxl_id, silent))

    def hardware_error(self, dxl_id: int, kind: str) -> float:
        """Raise a hardware error (overload, overheating, input_voltage, ...); returns the time."""
        return float(self.call("hardware_error", dxl_id, kind))

    def get(self, dxl_id: int, register: str) -> int:
        """A register's value now."""
        return int(self.call("get", dxl_id, register))

    def force(self, dxl_id: int, register: str, value: int) -> None:
        """Set a register regardless of access rules (temperature, voltage, ...)."""
        self.call("force", dxl_id, register, value)

    def set_firmware(self, dxl_id: int, firmware: int) -> None:
        self.call("set_firmware", dxl_id, firmware)

    def goal_log(self, clear: bool = True) -> dict[int, list[tuple[float, int]]]:
        """Every Goal Position write per servo since the last call: (time [s], ticks)."""
        return self.call("goal_log", clear)  # type: ignore[return-value]

    def torque_log(self, clear: bool = True) -> dict[int, list[tuple[float, int]]]:
        """Every Torque Enable write per servo since the last call: (time [s], value)."""
        return self.call("torque_log", clear)  # type: ignore[return-value]

    def stats(self) -> dict[str, int]:
        return self.call("stats")  # type: ignore[return-value]

    def hold_next_reply(self, count: int = 1) -> None:
        """Hold back the next ``count`` replies; each comes out just before the reply after."""
        self.call("hold_next_reply", count)

    def drop_next_replies(self, count: int = 1) -> None:
        """Drop the next ``count`` replies (whatever they answer)."""
        self.call("drop_next_replies", count)

    def ids(self) -> list[int]:
        return self.call("ids")  # type: ignore[return-value]

    def set_boot_time(self, seconds: float) -> None:
        self.call("set_boot_time", seconds)

    def sync(self) -> None:
        """Wait until the emulator has handled everything the host sent (e.g. a Sync Write)."""
        self.call("sync")

    def schedule(self, at: float, name: str, *args: object) -> None:
        """Run ``name(*args)`` inside the emulator at time ``at`` [s, monotonic].

        ``name`` is hardware_error, silence, set_faults or force; nothing passes between
        host and emulator at that moment, so the fault lands at a clean random time.
        """
        self.call("schedule", at, name, *args)

    def fired(self) -> list[tuple[str, tuple, float]]:
        """The scheduled commands run so far: (name, args, time [s])."""
        return self.call("fired")  # type: ignore[return-value]

    def vanish(self) -> None:
        """Close the pty: the port disappears under the host."""
        self.call("vanish")
