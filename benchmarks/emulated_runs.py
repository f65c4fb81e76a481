"""Shared by the Dynamixel benchmarks: one connect on a fresh emulated bus, and a held pose.

``slow_replies.py`` and ``loaded_host.py`` each run the reference rig's servos on an
emulator in its own process, hold the start pose for some cycles, and count where a
safe stop came; this is that part.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robodress.errors import HardwareError
from robodress.hal.dynamixel.backend import DynamixelBackend
from robodress.hal.dynamixel.emulator import Emulator
from robodress.hal.dynamixel.emulator.rig import emulated_backend
from robodress.model import RigModel


def connected_run(
    rig: RigModel,
    slack_ms: float,
    body: Callable[[DynamixelBackend, Emulator, dict], None],
    **fields: object,
) -> dict:
    """Connect a backend on a fresh emulated bus and run ``body(backend, emulator, out)``.

    Returns:
        ``out``: ``fields``, what ``body`` added, and ``stopped_at`` (None, or the cycle
        of a safe stop; 0 when the connect itself failed) and its ``reason``.
    """
    be, emu = emulated_backend(rig, mode="process", slack_ms=slack_ms)
    out: dict = {**fields, "stopped_at": None, "reason": ""}
    try:
        with be:
            body(be, emu, out)
    except HardwareError as exc:
        out["stopped_at"] = out["stopped_at"] or 0
        out["reason"] = out["reason"] or str(exc).splitlines()[0]
    finally:
        emu.stop()
    return out


def hold_pose(be: DynamixelBackend, q: np.ndarray, cycles: int, out: dict) -> int:
    """Send ``q`` for ``cycles`` cycles or until a safe stop (noted in ``out``).

    Returns:
        The cycles whose goal was held (their state read failed). ``out["cycles"]`` is
        the cycles run.
    """
    held = 0
    out["cycles"] = 0
    for k in range(cycles):
        try:
            held += be.send_positions(q).held
            be.wait_for_tick()
        except HardwareError as exc:
            out["stopped_at"], out["reason"] = k + 1, str(exc).splitlines()[0]
            break
        if be.stop_report is not None:
            out["stopped_at"], out["reason"] = k + 1, str(be.stop_report)
            break
        out["cycles"] = k + 1
    return held
