"""Stopping a session: Enter or space at the terminal, Ctrl-C."""

from __future__ import annotations

import os
import select
import signal
import sys
import termios
import threading
import tty
from types import TracebackType
from typing import Any

from robodress.errors import SafetyError


class OperatorStop(SafetyError):
    """The person at the rig stopped the session (Enter, space or Ctrl-C)."""


class StopKeys:
    """Enter / space at a terminal and Ctrl-C set :attr:`event` (a second Ctrl-C interrupts).

    Args:
        event: The event to set (a new one when None).
        keys: Watch the terminal (only when stdin is one).
    """

    def __init__(self, event: threading.Event | None = None, keys: bool = True) -> None:
        self.event = event or threading.Event()
        self.reason = "stopped by the operator"
        self._keys = keys and sys.stdin.isatty()
        self._done = threading.Event()
        self._old_tty: list | None = None
        self._old_sigint: Any = None
        self._thread: threading.Thread | None = None

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self.event.is_set():
            raise KeyboardInterrupt
        self.reason = "stopped by Ctrl-C"
        self.event.set()

    def _watch(self) -> None:
        fd = sys.stdin.fileno()
        while not self._done.is_set():
            if select.select([fd], [], [], 0.1)[0]:
                if os.read(fd, 1) in (b"\n", b"\r", b" "):
                    self.reason = "stopped by the operator (stop key)"
                    self.event.set()

    def __enter__(self) -> StopKeys:
        if threading.current_thread() is threading.main_thread():
            self._old_sigint = signal.signal(signal.SIGINT, self._on_sigint)
        if self._keys:
            fd = sys.stdin.fileno()
            self._old_tty = termios.tcgetattr(fd)
            tty.setcbreak(fd)
            self._thread = threading.Thread(target=self._watch, daemon=True, name="stop-keys")
            self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._old_tty is not None:
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._old_tty)
        if self._old_sigint is not None:
            signal.signal(signal.SIGINT, self._old_sigint)
