"""Emulated servos for a hardware config, and backends on them (tests, benchmarks, demos)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robodress.hal.dynamixel.backend import DynamixelBackend
from robodress.hal.dynamixel.bus import DynamixelBus
from robodress.hal.dynamixel.config import HardwareConfig, load_hw_config
from robodress.hal.dynamixel.emulator.handle import Emulator
from robodress.hal.dynamixel.emulator.server import EmulatorOptions
from robodress.hal.dynamixel.emulator.servo import ServoSpec
from robodress.hal.dynamixel.registers import BAUD_RATES
from robodress.model.rig import REPO_ROOT, RigModel

#: The reference rig's hardware config.
REFERENCE_CONFIG = REPO_ROOT / "hw_config" / "reference_rig.yaml"


def specs_for_config(
    config: HardwareConfig, q: np.ndarray, firmware: int = 48, calibrated: bool = True
) -> list[ServoSpec]:
    """One :class:`ServoSpec` per joint, at joint angles ``q`` [rad] (shape (nq,)).

    Args:
        config: The hardware config (ids, models, calibration).
        q: Joint angles the servos start at.
        firmware: Firmware Version of every servo.
        calibrated: The servos already hold the Homing Offsets the calibration asks for.
    """
    codes = {v: k for k, v in BAUD_RATES.items()}
    ticks = config.tick_map().to_ticks(np.asarray(q, dtype=float))
    out = []
    for j, t in zip(config.joints, ticks):
        homing = j.homing_offset if calibrated else 0
        out.append(ServoSpec(j.dxl_id, j.table.model, int(t) - j.homing_offset,
                             codes[config.file.baud], firmware, homing))
    return out


_SHARED: dict[str, object] = {}


def emulated_backend(
    rig: RigModel,
    config_path: str | Path | None = None,
    q: np.ndarray | None = None,
    mode: str = "thread",
    options: EmulatorOptions | None = None,
    latency_ms: float = 0.5,
    slack_ms: float = 6.0,
    **backend_kwargs: object,
) -> tuple[DynamixelBackend, Emulator]:
    """A :class:`DynamixelBackend` on a fresh emulated bus of the config's servos.

    Args:
        rig: The rig.
        config_path: Hardware config (the reference rig's by default).
        q: Start pose of the servos [rad] (the rig's home by default).
        mode: Emulator in a ``"thread"`` or its own ``"process"``.
        options: Emulator options.
        latency_ms: Port latency for the packet timeouts [ms].
        slack_ms: Timeout slack [ms] (scheduling of the emulator).
        **backend_kwargs: Passed to :class:`DynamixelBackend`.

    Returns:
        The unconnected backend and the running emulator (stop it when done).
    """
    config = load_hw_config(config_path or REFERENCE_CONFIG, rig)
    q = rig.home if q is None else q
    emu = Emulator(specs_for_config(config, q), mode, options).start()
    bus = DynamixelBus(emu.port, config.file.baud, latency_ms=latency_ms, slack_ms=slack_ms)
    return DynamixelBackend(rig, config, bus=bus, **backend_kwargs), emu


def shared_emulated_backend(rig: RigModel) -> DynamixelBackend:
    """A new backend on one emulated reference-rig bus shared by the whole process (thread)."""
    emu = _SHARED.get("emulator")
    config = load_hw_config(REFERENCE_CONFIG, rig)
    if emu is None:
        emu = Emulator(specs_for_config(config, rig.home), "thread").start()
        _SHARED["emulator"] = emu
    port = emu.port  # type: ignore[attr-defined]
    bus = DynamixelBus(port, config.file.baud, latency_ms=0.5, slack_ms=6.0)
    return DynamixelBackend(rig, config, bus=bus)
