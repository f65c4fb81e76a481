"""The steps of connecting to the servos, each a function of the bus and the config.

Nothing is written before :func:`check_servos` has seen every servo answer with
the configured model and no hardware error. EEPROM items are written only where
they differ and only with torque off; the goal is set to the present position
before torque goes on, so there is no start-up jump.
"""

from __future__ import annotations

import logging

import numpy as np

from robodress.errors import HardwareError
from robodress.hal.dynamixel.bus import DynamixelBus, PingInfo
from robodress.hal.dynamixel.config import HardwareConfig, HwConfigFile, ServoJoint
from robodress.hal.dynamixel.registers import (
    FAST_SYNC_READ_MIN_FIRMWARE,
    OPERATING_MODES,
    PROFILE_ACCELERATION_UNIT,
    WATCHDOG_UNIT_S,
    Register,
    decode_hardware_error,
)
from robodress.hal.dynamixel.safety_layer import (
    ServoFault,
    ServoFaultError,
    ServoInfo,
    StopReport,
)
from robodress.hal.dynamixel.state_block import StateLayout
from robodress.hal.dynamixel.units import (
    TickMap,
    pack,
    profile_acceleration_units,
    profile_velocity_units,
)
from robodress.safety import JointLimits

log = logging.getLogger(__name__)


def check_servos(bus: DynamixelBus, config: HardwareConfig, now: float) -> dict[int, PingInfo]:
    """Ping every servo; check its model and that it has no hardware error (writes nothing).

    Raises:
        HardwareError: A servo is missing or of another model.
        ServoFaultError: A servo reports a hardware error (clear it with a reboot).
    """
    infos, missing = {}, []
    for j in config.joints:
        info = bus.ping(j.dxl_id)
        if info is None:
            missing.append(f"{j.dxl_id} ({j.joint})")
        else:
            infos[j.dxl_id] = info
    if missing:
        raise HardwareError(f"servos {', '.join(missing)} do not answer on "
                            f"{bus.port.port_name} at {bus.baud} baud: check power, wiring, "
                            "ids and baud")
    for j in config.joints:
        if infos[j.dxl_id].model_number != j.table.number:
            found = infos[j.dxl_id].model or infos[j.dxl_id].model_number
            raise HardwareError(f"servo {j.dxl_id} ({j.joint}) is a {found}; "
                                f"{config.path.name} says {j.table.model}")
    faults = []
    for j in config.joints:
        bits = bus.read(j.dxl_id, j.table, Register.HARDWARE_ERROR_STATUS)
        if bits:
            info = ServoInfo(j.dxl_id, j.joint, j.table.model)
            faults.append(ServoFault(info, "hardware_error", bits, decode_hardware_error(bits)))
    if faults:
        raise ServoFaultError(StopReport(
            "hardware error at connect: clear it with DynamixelBackend.reboot()",
            tuple(faults), now))
    return infos


def use_fast_sync_read(mode: str, infos: dict[int, PingInfo]) -> bool:
    """Fast Sync Read when asked (``on``) or when every servo's firmware answers it (``auto``)."""
    firmware_ok = all(i.firmware >= FAST_SYNC_READ_MIN_FIRMWARE for i in infos.values())
    return mode == "on" or (mode == "auto" and firmware_ok)


def configure_servo(
    bus: DynamixelBus,
    cfg: HwConfigFile,
    j: ServoJoint,
    k: int,
    limits: JointLimits,
    tick_map: TickMap,
    layout: StateLayout,
) -> None:
    """Set one servo up: EEPROM first (torque off, only what differs), then RAM.

    RAM: Status Return Level 2, Bus Watchdog off (clearing a trip), Profile Velocity
    and Acceleration from ``limits``, the indirect addresses of the state block.

    Args:
        bus: The open bus.
        cfg: The hardware config file.
        j: The servo's joint.
        k: Its index in q.
        limits: The backend's joint limits (speed-scaled).
        tick_map: Conversions of every servo.
        layout: The state block.
    """
    t, i = j.table, j.dxl_id
    want = {
        Register.OPERATING_MODE: OPERATING_MODES[cfg.operating_mode],
        Register.RETURN_DELAY_TIME: cfg.return_delay_us // 2,
        Register.HOMING_OFFSET: j.homing_offset,
    }
    drive = bus.read(i, t, Register.DRIVE_MODE)
    want[Register.DRIVE_MODE] = drive & ~0b101  # normal direction, velocity-based profile
    if cfg.operating_mode == "position":  # a second layer under the host's limits
        ends = [int(tick_map.to_ticks(lim)[k]) for lim in (limits.q_min, limits.q_max)]
        want[Register.MIN_POSITION_LIMIT], want[Register.MAX_POSITION_LIMIT] = sorted(ends)
    changes = {r: v for r, v in want.items() if bus.read(i, t, r) != v}
    if changes:
        if bus.read(i, t, Register.TORQUE_ENABLE):
            log.warning("servo %d (%s): torque off to change %s", i, j.joint,
                        [r.value for r in changes])
            bus.write(i, t, Register.TORQUE_ENABLE, 0)
        for r, v in changes.items():
            bus.write(i, t, r, v)
    bus.write(i, t, Register.STATUS_RETURN_LEVEL, 2)
    bus.write(i, t, Register.BUS_WATCHDOG, 0)  # clears a watchdog trip too
    vel = profile_velocity_units(limits.v_max[k : k + 1], t.velocity_unit)[0]
    acc = profile_acceleration_units(limits.a_max[k : k + 1], PROFILE_ACCELERATION_UNIT)[0]
    bus.write(i, t, Register.PROFILE_VELOCITY, int(vel))
    bus.write(i, t, Register.PROFILE_ACCELERATION, int(acc))
    if layout.mode == "indirect":
        first = layout.indirect[0][0]
        data = [b for _, target in layout.indirect for b in pack(target, 2)]
        bus.write_bytes(i, first, data)


def check_start_pose(q: np.ndarray, limits: JointLimits, names: list[str],
                     tolerance: float) -> None:
    """Refuse to switch on when a joint is outside its limits by more than ``tolerance`` [rad]."""
    out = (q < limits.q_min - tolerance) | (q > limits.q_max + tolerance)
    if out.any():
        bad = [f"{names[k]}={q[k]:.3f}" for k in np.flatnonzero(out)]
        raise HardwareError(f"joints outside their limits at connect: {bad}; move them "
                            "into range by hand (torque is off) or check the calibration")


def switch_on(bus: DynamixelBus, config: HardwareConfig, present: np.ndarray) -> None:
    """Goal = present position, then torque on, then arm the Bus Watchdog.

    Args:
        bus: The open bus.
        config: The hardware config.
        present: Present Position of each servo [ticks], in q order.
    """
    goal = config.joints[0].table.spec(Register.GOAL_POSITION).address
    bus.sync_write(goal, 4, {i: int(t) for i, t in zip(config.ids, present)})
    for j in config.joints:
        bus.write(j.dxl_id, j.table, Register.TORQUE_ENABLE, 1)
    wd = max(1, round(config.safety.watchdog_ms * 1e-3 / WATCHDOG_UNIT_S))
    for j in config.joints:
        bus.write(j.dxl_id, j.table, Register.BUS_WATCHDOG, wd)
