"""Live viewers of a twin run: MuJoCo's passive viewer, or MuJoCo Studio in a browser.

Both are tick observers of :class:`~robodress.hal.sim.SimBackend` (created before the
model exists; they attach at the first tick). The passive viewer needs a display;
without one it logs one message and the run goes on. The Studio web viewer serves the
live simulation at ``http://localhost:PORT/``; it has no authentication, so it is
bound to the loopback interface only (reach it from elsewhere with an SSH tunnel).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from typing import Any

import mujoco

log = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
_bind_lock = threading.Lock()
_bound: list[int] = []  # ports the Studio servers of this process bound, in order


def has_display() -> bool:
    """Whether a window can be opened (X11 or Wayland)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class PassiveViewer:
    """MuJoCo's interactive viewer window, synced once per tick."""

    def __init__(self) -> None:
        self._viewer: Any = None
        self.enabled = True

    def on_tick(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if not self.enabled:
            return
        if self._viewer is None:
            if not has_display():
                log.warning("no display for the viewer (DISPLAY unset); the run goes on")
                self.enabled = False
                return
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(model, data)
        if not self._viewer.is_running():
            self.enabled = False
            return
        self._viewer.sync()

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _loopback_only() -> None:
    """Make MuJoCo Studio's web server bind the loopback interface (it binds all)."""
    from mujoco.studio.web import web_server

    with _bind_lock:
        if getattr(web_server.bind_public_socket, "_robodress_loopback", False):
            return
        original = web_server.bind_public_socket

        def bind_loopback(host: str, port: int = 0):  # noqa: ANN202 - a socket
            del host
            sock = original(LOOPBACK, port)
            _bound.append(int(sock.getsockname()[1]))
            return sock

        bind_loopback._robodress_loopback = True  # type: ignore[attr-defined]
        web_server.bind_public_socket = bind_loopback


def _listening(port: int) -> bool:
    try:
        socket.create_connection((LOOPBACK, port), timeout=0.2).close()
    except OSError:
        return False
    return True


class StudioViewer:
    """MuJoCo Studio's web viewer on ``localhost:port`` showing the live simulation.

    Args:
        port: HTTP port, 0 for the first free one from 8080.
    """

    def __init__(self, port: int = 0) -> None:
        self.port = int(port)
        self._handle: Any = None
        self.enabled = True
        self.url: str | None = None

    def on_tick(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if not self.enabled:
            return
        if self._handle is None and not self._open(model, data):
            return
        self._handle.sync()

    def _open(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        try:
            from mujoco.studio import launch_web, viewer_protocol

            _loopback_only()
            seen = len(_bound)
            config = viewer_protocol.ViewerConfig(
                gfx="web", http_port=self.port, title="robodress twin"
            )
            self._handle = launch_web.launch(config)
            self._handle.set_model(model, data=data)
        except (ImportError, OSError, RuntimeError) as exc:
            log.warning("no Studio viewer: %s; the run goes on", exc)
            self.enabled = False
            return False
        deadline = time.monotonic() + 10.0
        while len(_bound) <= seen and time.monotonic() < deadline:
            time.sleep(0.01)
        if len(_bound) > seen:
            self.port = _bound[seen]
            self.url = f"http://localhost:{self.port}/"
            while time.monotonic() < deadline and not _listening(self.port):
                time.sleep(0.02)
        log.info("MuJoCo Studio web viewer (loopback only): %s", self.url or "see the banner")
        return True

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


def open_viewer(studio: bool = False, port: int = 0) -> PassiveViewer | StudioViewer:
    """A live viewer for a run: Studio's web viewer if ``studio``, else the passive one."""
    return StudioViewer(port) if studio else PassiveViewer()
