"""What a session checks and prints before anything moves (the servos are only read)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from robodress.control import tasks
from robodress.control.session import pose_vector
from robodress.errors import HardwareError
from robodress.hal.dynamixel.backend import DynamixelBackend
from robodress.hal.dynamixel.bus import DynamixelBus
from robodress.hal.dynamixel.config import HardwareConfig
from robodress.hal.dynamixel.registers import Register, decode_hardware_error
from robodress.model import RigModel

#: Exit codes of a session.
EXIT_OK, EXIT_FAULT, EXIT_USAGE, EXIT_OPERATOR, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

#: Action types that never look at the cloth (a drag does only with ``offset_from``).
BLIND_ACTIONS = frozenset({"track", "idle", "grip", "release", "stretch", "drag"})


def cloth_needs(task: tasks.Task) -> list[tuple[int, str]]:
    """Actions that need a cloth observation: (index, type)."""
    return [
        (i, a.type)
        for i, a in enumerate(task.actions)
        if a.type not in BLIND_ACTIONS or getattr(a, "offset_from", None) is not None
    ]


def precheck(bus: DynamixelBus, config: HardwareConfig) -> np.ndarray:
    """The rig's pose [rad] read with torque untouched; raises naming servos that are not ready.

    Raises:
        HardwareError: A servo is silent, of another model or has a hardware error.
    """
    problems, ticks = [], []
    with bus:
        for j in config.joints:
            info = bus.ping(j.dxl_id)
            who = f"servo {j.dxl_id} ({j.joint})"
            if info is None:
                problems.append(f"{who} does not answer")
                continue
            if info.model_number != j.table.number:
                problems.append(f"{who} is a {info.model}, the config says {j.table.model}")
                continue
            bits = bus.read(j.dxl_id, j.table, Register.HARDWARE_ERROR_STATUS)
            if bits:
                problems.append(f"{who}: {', '.join(decode_hardware_error(bits))}")
            present = bus.read(j.dxl_id, j.table, Register.PRESENT_POSITION)
            homing = bus.read(j.dxl_id, j.table, Register.HOMING_OFFSET)
            ticks.append(present - homing + j.homing_offset)
    if problems:
        raise HardwareError(
            f"not ready on {bus.port.port_name}: {'; '.join(problems)} (robodress-check tells more)"
        )
    return config.tick_map().to_rad(np.array(ticks, dtype=np.int64))


def min_time(dq: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> float:
    """Shortest time of a straight joint move ``dq`` [rad] within ``v_max``, ``a_max`` [s]."""
    d = np.abs(dq)
    ramp = v_max**2 / a_max
    t = np.where(d > ramp, d / v_max + v_max / a_max, 2.0 * np.sqrt(d / a_max))
    return float(t.max()) if len(t) else 0.0


def plan_lines(
    task: tasks.Task,
    rig: RigModel,
    backend: DynamixelBackend,
    q_now: np.ndarray,
    q_start: np.ndarray,
) -> tuple[list[str], float, float]:
    """The plan in words, the expected time [s] and the extra time actions may take [s]."""
    lim = backend.limits
    t_move = min_time(q_start - q_now, lim.v_max, lim.a_max)
    lines = [f"  0 move to the start pose '{task.start_pose}'  >= {t_move:.1f} s"]
    expected, extra, q = t_move, 0.0, q_start
    for i, a in enumerate(task.actions):
        if a.type == "track":
            t = 0.0
            for p in a.poses:
                q_next = pose_vector(rig, q, task.poses[p])
                t += min_time(q_next - q, lim.v_max, lim.a_max)
                q = q_next
            expected += t
            text = f"track {', '.join(a.poses)}  >= {t:.1f} s"
        elif a.type == "idle":
            expected += a.seconds
            text = f"idle {a.seconds:g} s"
        elif a.type in ("grip", "release"):
            text = f"{a.type} {a.effector}" + (f" on {a.feature}" if a.type == "grip" else "")
        else:
            limit = getattr(a, "timeout", None) or getattr(a, "max_seconds", None)
            extra += limit or 0.0
            text = f"{a.type} {a.effector}" + (f"  <= {limit:g} s" if limit else "")
        lines.append(f"  {i + 1} {text}")
    return lines, expected, extra


def previous_sessions(root: Path, config: HardwareConfig) -> int:
    """Hardware sessions that ended without a fault on this config and calibration."""
    n = 0
    for summary in root.glob("*/summary.json"):
        try:
            s = json.loads(summary.read_text())
        except (OSError, ValueError):
            continue
        if (
            s.get("kind") == "hil"
            and s.get("hw_config") == str(config.path.resolve())
            and s.get("calibration_created") == config.calibration.created
            and s.get("exit_code") == EXIT_OK
        ):
            n += 1
    return n
