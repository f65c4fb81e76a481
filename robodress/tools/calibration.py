"""Calibration steps on the bus: homing, range recording and the direction check.

No prompts here: the tool (:mod:`robodress.tools.calibrate`) asks the person and
passes the answers in. The model, per servo::

    q = direction * (raw - zero - offset) * 2 pi / ticks_per_rev

where ``raw`` is the encoder position (Present Position minus the Homing Offset
register). Homing reads ``raw`` with the rig posed at the MJCF ``home`` keyframe
and solves for ``offset``; the offset is then applied on the host (nothing in
the servo) or written to the servo's Homing Offset register as ``-offset``. In
position mode a servo honours a Homing Offset of at most +-1024 ticks, so larger
offsets go to the host there; in extended-position mode either works.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robodress.errors import ConfigError, HardwareError, UnknownNameError
from robodress.hal.dynamixel.bus import DynamixelBus
from robodress.hal.dynamixel.config import (
    POSITION_MODE_HOMING_LIMIT,
    CalibrationFile,
    HwConfigFile,
    JointCalibration,
)
from robodress.hal.dynamixel.registers import (
    OPERATING_MODES,
    PROFILE_ACCELERATION_UNIT,
    ControlTable,
    Register,
    control_table,
)
from robodress.hal.dynamixel.units import profile_acceleration_units, profile_velocity_units
from robodress.model import RigModel

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CalJoint:
    """A joint to calibrate: its servo and the range it must cover [rad]."""

    joint: str
    index: int
    dxl_id: int
    table: ControlTable
    direction: int
    lower: float
    upper: float

    @property
    def rad_per_tick(self) -> float:
        return 2.0 * math.pi / self.table.ticks_per_rev


def resolve_joints(
    file: HwConfigFile, rig: RigModel, previous: CalibrationFile | None, path: Path
) -> list[CalJoint]:
    """The config's joints in q order; direction from the config, else the last calibration."""
    out = []
    for i, e in enumerate(file.joints):
        try:
            joint = rig.joints[rig.joint_index(e.joint)]
        except UnknownNameError:
            raise ConfigError(
                path, f"joints[{i}].joint", f"no joint {e.joint!r} in the rig", rig.joint_names
            ) from None
        direction = e.direction
        if direction is None and previous is not None and e.joint in previous.joints:
            direction = previous.joints[e.joint].direction
        lo, hi = e.limits if e.limits is not None else (joint.lower, joint.upper)
        out.append(
            CalJoint(
                e.joint,
                joint.index,
                e.id,
                control_table(e.model),
                direction or 1,
                float(lo),
                float(hi),
            )
        )
    return sorted(out, key=lambda j: j.index)


def offset_for_pose(raw: int, q: float, direction: int, table: ControlTable) -> int:
    """Offset [ticks] that makes encoder position ``raw`` read as joint angle ``q`` [rad]."""
    rad_per_tick = 2.0 * math.pi / table.ticks_per_rev
    return int(raw - table.zero_ticks - round(direction * q / rad_per_tick))


def angle_of(raw: float, cal: JointCalibration, table: ControlTable) -> float:
    """Joint angle [rad] of encoder position ``raw`` [ticks] under ``cal``."""
    return (
        cal.direction
        * (raw - table.zero_ticks - cal.offset)
        * 2.0
        * math.pi
        / (table.ticks_per_rev)
    )


def flipped(cal: JointCalibration, q_home: float, table: ControlTable) -> JointCalibration:
    """``cal`` with the other direction, homed at the same pose ``q_home`` [rad].

    The offset keeps ``q_home`` where it was; the recorded range mirrors about it.
    """
    ticks = cal.direction * q_home * table.ticks_per_rev / (2.0 * math.pi)
    lo, hi = cal.range
    return JointCalibration(
        offset=int(round(cal.offset + 2.0 * ticks)),
        direction=-cal.direction,
        range=(2 * q_home - hi, 2 * q_home - lo),
        offset_applied=cal.offset_applied,
    )


def where_to_apply(requested: str, offset: int, mode: str) -> tuple[str, str | None]:
    """``host`` or ``servo`` for an offset, with a note when the request cannot be honoured."""
    if requested == "servo" and mode == "position" and abs(offset) > POSITION_MODE_HOMING_LIMIT:
        return "host", (
            f"offset {offset} exceeds the +-{POSITION_MODE_HOMING_LIMIT} ticks "
            "position mode honours: applied on the host (the joint may then need "
            "operating_mode: extended_position)"
        )
    return requested, None


def torque_off(bus: DynamixelBus, joints: list[CalJoint]) -> None:
    """Switch torque off on every servo of ``joints`` (the arms go limp)."""
    for j in joints:
        bus.write(j.dxl_id, j.table, Register.TORQUE_ENABLE, 0)


def read_raw(bus: DynamixelBus, j: CalJoint) -> tuple[int, int]:
    """(encoder position, Homing Offset register) [ticks] of one servo."""
    present = bus.read(j.dxl_id, j.table, Register.PRESENT_POSITION)
    homing = bus.read(j.dxl_id, j.table, Register.HOMING_OFFSET)
    return present - homing, homing


@dataclass
class HomingResult:
    """One joint's homing: the encoder at home, the offset and where it is applied."""

    joint: str
    dxl_id: int
    raw: int
    offset: int
    offset_applied: str
    q_read: float
    note: str | None = None


def home(
    bus: DynamixelBus,
    joints: list[CalJoint],
    q_home: np.ndarray,
    apply: dict[str, str],
    mode: str,
    dry_run: bool,
) -> list[HomingResult]:
    """Offsets that make the rig's present pose read as ``q_home`` (shape (nq,)) [rad].

    Torque goes off first. Unless ``dry_run``, a servo-applied offset is written to the
    Homing Offset register (with the config's operating mode set first, so the servo
    honours it), a host-applied one clears the register; each joint is then read back.
    """
    torque_off(bus, joints)
    out = []
    for j in joints:
        raw, _ = read_raw(bus, j)
        offset = offset_for_pose(raw, float(q_home[j.index]), j.direction, j.table)
        applied, note = where_to_apply(apply.get(j.joint, "host"), offset, mode)
        if not dry_run:
            if bus.read(j.dxl_id, j.table, Register.OPERATING_MODE) != OPERATING_MODES[mode]:
                bus.write(j.dxl_id, j.table, Register.OPERATING_MODE, OPERATING_MODES[mode])
            bus.write(
                j.dxl_id, j.table, Register.HOMING_OFFSET, -offset if applied == "servo" else 0
            )
            raw, _ = read_raw(bus, j)
        cal = JointCalibration(offset=offset, direction=j.direction, range=(0.0, 0.0))
        out.append(
            HomingResult(j.joint, j.dxl_id, raw, offset, applied, angle_of(raw, cal, j.table), note)
        )
    return out


class RangeRecorder:
    """Smallest and largest angle of each joint while a person moves them by hand.

    Args:
        bus: The open bus.
        joints: The joints to watch.
        calibration: Offset and direction of each joint (by name).
    """

    def __init__(
        self, bus: DynamixelBus, joints: list[CalJoint], calibration: dict[str, JointCalibration]
    ) -> None:
        self.bus = bus
        self.joints = joints
        self.cal = [calibration[j.joint] for j in joints]
        n = len(joints)
        self.lo = np.full(n, np.inf)
        self.hi = np.full(n, -np.inf)
        self.raw_lo = np.full(n, np.inf)
        self.raw_hi = np.full(n, -np.inf)
        self.samples = 0
        self._homing = np.zeros(n)
        address = joints[0].table.spec(Register.PRESENT_POSITION).address
        self._reader = bus.group_reader(address, 4, [j.dxl_id for j in joints], fast=False)

    def start(self) -> None:
        """Torque off on every joint and note the Homing Offsets."""
        torque_off(self.bus, self.joints)
        self._homing = np.array([read_raw(self.bus, j)[1] for j in self.joints], dtype=float)

    def sample(self) -> np.ndarray:
        """Read every joint once; returns the angles [rad], shape (n,) (NaN if missing)."""
        self.bus.group_read(self._reader)
        q = np.full(len(self.joints), np.nan)
        for k, j in enumerate(self.joints):
            data = self._reader.received.get(j.dxl_id)
            if data is None:
                continue
            raw = int.from_bytes(data, "little", signed=True) - self._homing[k]
            q[k] = angle_of(raw, self.cal[k], j.table)
            self.raw_lo[k], self.raw_hi[k] = min(self.raw_lo[k], raw), max(self.raw_hi[k], raw)
        self.samples += 1
        self.lo, self.hi = np.fmin(self.lo, q), np.fmax(self.hi, q)
        return q

    def ranges(self) -> dict[str, tuple[float, float]]:
        """Recorded (min, max) [rad] per joint."""
        return {j.joint: (float(a), float(b)) for j, a, b in zip(self.joints, self.lo, self.hi)}

    def shortfalls(self) -> dict[str, tuple[float, float]]:
        """How far each recorded range falls short of the joint's range [rad] (low, high)."""
        out = {}
        for j, a, b in zip(self.joints, self.lo, self.hi):
            short = (max(0.0, a - j.lower), max(0.0, j.upper - b))
            if short[0] > 1e-9 or short[1] > 1e-9:
                out[j.joint] = short
        return out

    def crossing_encoder_zero(self) -> list[str]:
        """Joints whose range spans the encoder's zero.

        After a power cycle on the far side of it, such a servo reads one turn off.
        """
        out = []
        for j, a, b in zip(self.joints, self.raw_lo, self.raw_hi):
            if np.isfinite(a) and a // j.table.ticks_per_rev != b // j.table.ticks_per_rev:
                out.append(j.joint)
        return out


@dataclass
class DirectionResult:
    """One joint's direction check: the commanded and the measured step [ticks]."""

    joint: str
    dxl_id: int
    step_rad: float
    commanded_ticks: int
    moved_ticks: int

    @property
    def follows(self) -> bool:
        """The servo moved the commanded way, at least half the step."""
        c, m = self.commanded_ticks, self.moved_ticks
        return c * m > 0 and abs(m) >= 0.5 * abs(c)


def step_joint(
    bus: DynamixelBus,
    j: CalJoint,
    cal: JointCalibration,
    mode: str,
    a_max: float,
    step_rad: float = 0.1,
    speed: float = 0.5,
    timeout: float = 3.0,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> DirectionResult:
    """Step one joint under torque and back; torque is off again afterwards.

    The step of ``step_rad`` [rad] goes toward the middle of the joint's recorded range,
    at ``speed`` [rad/s] and ``a_max`` [rad/s^2].
    """
    t, i = j.table, j.dxl_id
    bus.write(i, t, Register.TORQUE_ENABLE, 0)
    try:
        if bus.read(i, t, Register.OPERATING_MODE) != OPERATING_MODES[mode]:
            bus.write(i, t, Register.OPERATING_MODE, OPERATING_MODES[mode])
        drive = bus.read(i, t, Register.DRIVE_MODE)
        if drive & 0b101:
            bus.write(i, t, Register.DRIVE_MODE, drive & ~0b101)
        bus.write(
            i,
            t,
            Register.PROFILE_VELOCITY,
            int(profile_velocity_units(np.array([speed]), np.array([t.velocity_unit]))[0]),
        )
        bus.write(
            i,
            t,
            Register.PROFILE_ACCELERATION,
            int(profile_acceleration_units(np.array([a_max]), PROFILE_ACCELERATION_UNIT)[0]),
        )
        p0 = bus.read(i, t, Register.PRESENT_POSITION)
        raw0 = p0 - bus.read(i, t, Register.HOMING_OFFSET)
        q0 = angle_of(raw0, cal, t)
        dq = step_rad if q0 <= 0.5 * (cal.range[0] + cal.range[1]) else -step_rad
        ticks = int(round(cal.direction * dq / j.rad_per_tick))
        bus.write(i, t, Register.GOAL_POSITION, p0)
        bus.write(i, t, Register.TORQUE_ENABLE, 1)
        bus.write(i, t, Register.GOAL_POSITION, p0 + ticks)
        p1 = _settle(bus, j, p0 + ticks, timeout, clock, sleep)
        bus.write(i, t, Register.GOAL_POSITION, p0)
        _settle(bus, j, p0, timeout, clock, sleep)
    finally:
        try:
            bus.write(i, t, Register.TORQUE_ENABLE, 0)
        except HardwareError as exc:
            log.error("servo %d (%s): torque could not be switched off: %s", i, j.joint, exc)
    return DirectionResult(j.joint, i, dq, ticks, p1 - p0)


def _settle(
    bus: DynamixelBus,
    j: CalJoint,
    goal: int,
    timeout: float,
    clock: Callable[[], float],
    sleep: Callable[[float], None],
) -> int:
    """Present Position once it is within 2 ticks of ``goal`` (or at ``timeout`` [s])."""
    end = clock() + timeout
    while True:
        p = bus.read(j.dxl_id, j.table, Register.PRESENT_POSITION)
        if abs(p - goal) <= 2 or clock() > end:
            return p
        sleep(0.01)
