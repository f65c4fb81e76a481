"""Hardware configs (``hw_config/*.yaml``) and calibration files, validated before any servo moves.

A hardware config maps the rig's MJCF joints to servos; it never restates the
MJCF (limits may only be tighter). A calibration file, written by the
calibration tool, gives per joint the offset [ticks], the direction and the
range recorded while calibrating, and where the offset is applied: in the
servo's Homing Offset register (``servo``) or on the host (``host``), never both.

:func:`load_hw_config` checks everything against the rig (unknown model,
duplicate ids, a joint missing from the MJCF, limits outside the MJCF's or the
servo's range, a missing calibration, a baud the servos do not have, a control
rate whose bus cycle does not fit in the period) and raises :class:`ConfigError` naming
the file and the field. File writers are atomic and keep a ``.bak`` copy.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from robodress.errors import ConfigError, UnknownNameError
from robodress.hal.dynamixel.cycle import CYCLE_SHARE, cycle_time
from robodress.hal.dynamixel.registers import (
    BAUD_RATES,
    EXTENDED_POSITION_RANGE,
    ControlTable,
    Register,
    control_table,
    known_models,
)
from robodress.hal.dynamixel.state_block import plan_state_layout
from robodress.hal.dynamixel.units import TickMap
from robodress.model.rig import RigModel
from robodress.yamlfile import read_yaml

log = logging.getLogger(__name__)

#: Position mode honours only this much Homing Offset [ticks].
POSITION_MODE_HOMING_LIMIT = 1024


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class JointEntry(_Strict):
    """One servo of the rig."""

    joint: str
    id: int = Field(ge=0, le=252)
    model: str
    direction: Literal[-1, 1] | None = None
    limits: tuple[float, float] | None = None


class GripperEntry(_Strict):
    """The servo that opens and closes an effector's gripper (positions [rad])."""

    joint: str
    effector: str
    open: float
    closed: float


class SafetyEntry(_Strict):
    """Safety settings of the hardware backend."""

    watchdog_ms: int = Field(default=100, ge=20, le=2540)
    max_failed_cycles: int = Field(default=3, ge=1)
    read_retries: int = Field(default=2, ge=0)
    temperature_warn_c: float = 65.0
    temperature_stop_c: float = 72.0
    voltage_min_v: float = 10.0
    voltage_max_v: float = 14.8
    voltage_warn_margin_v: float = 0.5
    stop: Literal["hold", "torque_off"] = "hold"


class CameraEntry(_Strict):
    """An optional camera and its pose in the world frame (4x4, row-major)."""

    kind: str = "oak-d"
    serial: str | None = None
    T_world_camera: list[list[float]]


class HwConfigFile(_Strict):
    """The YAML schema of a hardware config."""

    port: str
    baud: int = 1_000_000
    latency_ms: float | None = Field(default=None, ge=0)
    control_rate_hz: float | None = Field(default=None, gt=0)
    operating_mode: Literal["position", "extended_position"] = "extended_position"
    return_delay_us: int = Field(default=2, ge=0, le=508)
    fast_sync_read: Literal["auto", "on", "off"] = "auto"
    state_read: Literal["auto", "indirect", "block"] = "auto"
    calibration: str
    joints: list[JointEntry]
    gripper: GripperEntry | None = None
    safety: SafetyEntry = Field(default_factory=SafetyEntry)
    camera: CameraEntry | None = None


class JointCalibration(_Strict):
    """Calibration of one joint: q = direction * (ticks - zero - offset) * 2 pi / resolution."""

    offset: int
    direction: Literal[-1, 1]
    range: tuple[float, float]
    offset_applied: Literal["host", "servo"] = "host"


class CalibrationFile(_Strict):
    """The YAML schema of a calibration file."""

    version: int = 1
    rig: str | None = None
    created: str | None = None
    joints: dict[str, JointCalibration]


@dataclass(frozen=True)
class ServoJoint:
    """A rig joint and its servo, resolved and checked.

    Attributes:
        joint: MJCF joint name.
        index: Position in the rig's q.
        dxl_id: Bus id.
        table: The model's control table.
        direction: +1 or -1.
        offset_ticks: Calibration offset [ticks].
        offset_applied: ``"host"`` or ``"servo"`` (Homing Offset register).
        q_min: Host-side lower limit [rad].
        q_max: Host-side upper limit [rad].
    """

    joint: str
    index: int
    dxl_id: int
    table: ControlTable
    direction: int
    offset_ticks: int
    offset_applied: str
    q_min: float
    q_max: float

    @property
    def host_offset(self) -> int:
        """Offset the host subtracts [ticks] (0 when the servo applies it)."""
        return self.offset_ticks if self.offset_applied == "host" else 0

    @property
    def homing_offset(self) -> int:
        """Value for the servo's Homing Offset register [ticks]."""
        return -self.offset_ticks if self.offset_applied == "servo" else 0


@dataclass(frozen=True)
class HardwareConfig:
    """A validated hardware config with its calibration, joints in the rig's q order."""

    path: Path
    calibration_path: Path
    file: HwConfigFile
    calibration: CalibrationFile
    joints: tuple[ServoJoint, ...]

    @property
    def ids(self) -> list[int]:
        return [j.dxl_id for j in self.joints]

    @property
    def safety(self) -> SafetyEntry:
        return self.file.safety

    def tick_map(self) -> TickMap:
        """Conversions of every servo, in q order."""
        js = self.joints
        return TickMap(
            direction=np.array([j.direction for j in js], dtype=np.int64),
            offset_ticks=np.array([j.host_offset for j in js], dtype=np.int64),
            zero_ticks=np.array([j.table.zero_ticks for j in js], dtype=np.int64),
            ticks_per_rev=np.array([j.table.ticks_per_rev for j in js], dtype=np.int64),
            velocity_unit=np.array([j.table.velocity_unit for j in js], dtype=float),
        )

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Host-side limits (q_min, q_max) [rad], shape (nq,)."""
        return np.array([j.q_min for j in self.joints]), np.array([j.q_max for j in self.joints])


# --- files ---------------------------------------------------------------------------------
def _read_yaml(path: Path, what: str) -> dict:
    data = read_yaml(path, what)
    if not isinstance(data, dict):
        raise ConfigError(path, None, f"a {what} file is a YAML mapping")
    return data


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _parse(model: type[BaseModel], data: dict, path: Path) -> BaseModel:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ConfigError(path, _loc(err["loc"]), err["msg"]) from None


def read_hw_config_file(path: str | Path) -> HwConfigFile:
    """Parse a hardware config's schema only (no rig checks)."""
    path = Path(path)
    return _parse(HwConfigFile, _read_yaml(path, "hardware config"), path)  # type: ignore[return-value]


def read_calibration(path: str | Path) -> CalibrationFile:
    """Parse a calibration file."""
    path = Path(path)
    return _parse(CalibrationFile, _read_yaml(path, "calibration"), path)  # type: ignore[return-value]


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if path.exists():
            shutil.copy2(path, path.with_name(path.name + ".bak"))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_calibration(path: str | Path, calibration: CalibrationFile) -> Path:
    """Write a calibration file atomically; an existing file is kept as ``<name>.bak``."""
    path = Path(path)
    data = calibration.model_dump(mode="json")
    for entry in data["joints"].values():
        entry["range"] = [float(x) for x in entry["range"]]
    header = (
        "# Calibration: q = direction * (ticks - 2048 - offset) * 2 pi / 4096;\n"
        "# offset_applied: host (the host subtracts it) or servo (Homing Offset register).\n"
    )
    _atomic_write(path, header + yaml.safe_dump(data, sort_keys=False))
    return path


def write_hw_config(path: str | Path, config: HwConfigFile) -> Path:
    """Write a hardware config atomically; an existing file is kept as ``<name>.bak``."""
    path = Path(path)
    data = config.model_dump(mode="json", exclude_none=True)
    _atomic_write(path, yaml.safe_dump(data, sort_keys=False))
    return path


# --- validation against the rig --------------------------------------------------------------
def servo_range(table: ControlTable, mode: str, cal: JointCalibration) -> tuple[float, float]:
    """The joint range [rad] the servo can reach in ``mode`` with this calibration."""
    if mode == "position":
        lo_t, hi_t = table.min_ticks, table.max_ticks
    else:
        lo_t, hi_t = -EXTENDED_POSITION_RANGE, EXTENDED_POSITION_RANGE
    host = cal.offset if cal.offset_applied == "host" else 0
    tm = TickMap.single(cal.direction, host, table.zero_ticks, table.ticks_per_rev)
    a, b = tm.to_rad(np.array([lo_t, hi_t]))
    return float(min(a, b)), float(max(a, b))


def load_hw_config(path: str | Path, rig: RigModel) -> HardwareConfig:
    """Load and check a hardware config and its calibration against ``rig``.

    Raises:
        ConfigError: Any problem, naming the file and the field; nothing is sent to a servo.
    """
    path = Path(path)
    cfg = read_hw_config_file(path)
    cal_path = (path.parent / cfg.calibration).resolve()
    if not cal_path.is_file():
        raise ConfigError(path, "calibration", f"the calibration file {cal_path} does not exist")
    cal = read_calibration(cal_path)
    joints = _check_joints(cfg, cal, path, cal_path, rig)
    _check_gripper(cfg, path, rig)
    _check_bus(cfg, joints, path, rig)
    s = cfg.safety
    if s.temperature_warn_c > s.temperature_stop_c:
        raise ConfigError(path, "safety.temperature_warn_c", "must not exceed temperature_stop_c")
    if s.voltage_min_v >= s.voltage_max_v:
        raise ConfigError(path, "safety.voltage_min_v", "must be below voltage_max_v")
    if cfg.camera is not None and np.asarray(cfg.camera.T_world_camera).shape != (4, 4):
        raise ConfigError(path, "camera.T_world_camera", "must be a 4x4 matrix")
    return HardwareConfig(path, cal_path, cfg, cal, tuple(sorted(joints, key=lambda j: j.index)))


def _check_joints(
    cfg: HwConfigFile, cal: CalibrationFile, path: Path, cal_path: Path, rig: RigModel
) -> list[ServoJoint]:
    seen_ids: dict[int, int] = {}
    seen_joints: dict[str, int] = {}
    out = []
    models = known_models()
    for i, e in enumerate(cfg.joints):
        where = f"joints[{i}]"
        if e.id in seen_ids:
            other = cfg.joints[seen_ids[e.id]].joint
            raise ConfigError(path, f"{where}.id", f"id {e.id} is also used by {other}")
        seen_ids[e.id] = i
        if e.joint in seen_joints:
            raise ConfigError(path, f"{where}.joint", f"{e.joint} is listed twice")
        seen_joints[e.joint] = i
        try:
            joint = rig.joints[rig.joint_index(e.joint)]
        except UnknownNameError:
            raise ConfigError(
                path, f"{where}.joint", f"no joint {e.joint!r} in {rig.path.name}",
                choices=rig.joint_names,
            ) from None
        try:
            table = control_table(e.model)
        except UnknownNameError:
            raise ConfigError(path, f"{where}.model", f"unknown model {e.model!r}",
                              choices=models) from None
        if joint.servo and control_table(joint.servo).model != table.model:
            raise ConfigError(path, f"{where}.model",
                              f"{e.model} but {rig.path.name} says {joint.servo} for {e.joint}")
        if e.joint not in cal.joints:
            raise ConfigError(cal_path, f"joints.{e.joint}", "no calibration for this joint")
        jc = cal.joints[e.joint]
        if e.direction is not None and e.direction != jc.direction:
            raise ConfigError(path, f"{where}.direction",
                              f"{e.direction} but the calibration says {jc.direction}")
        if (jc.offset_applied == "servo" and cfg.operating_mode == "position"
                and abs(jc.offset) > POSITION_MODE_HOMING_LIMIT):
            raise ConfigError(cal_path, f"joints.{e.joint}.offset",
                              f"position mode honours a Homing Offset of at most "
                              f"+-{POSITION_MODE_HOMING_LIMIT} ticks; apply it on the host")
        lo, hi = e.limits if e.limits is not None else (joint.lower, joint.upper)
        if not lo < hi:
            raise ConfigError(path, f"{where}.limits", f"lower {lo} must be below upper {hi}")
        if lo < joint.lower - 1e-9 or hi > joint.upper + 1e-9:
            raise ConfigError(path, f"{where}.limits", f"[{lo}, {hi}] lies outside the MJCF "
                              f"range [{joint.lower}, {joint.upper}] of {e.joint}")
        s_lo, s_hi = servo_range(table, cfg.operating_mode, jc)
        if lo < s_lo or hi > s_hi:
            raise ConfigError(path, f"{where}.limits", f"[{lo}, {hi}] lies outside the servo's "
                              f"range [{s_lo:.4f}, {s_hi:.4f}] in {cfg.operating_mode} mode")
        r_lo, r_hi = jc.range
        if lo < r_lo - 1e-9 or hi > r_hi + 1e-9:
            raise ConfigError(path, f"{where}.limits", f"[{lo}, {hi}] lies outside the range "
                              f"[{r_lo}, {r_hi}] recorded in {cal_path.name}")
        out.append(ServoJoint(e.joint, joint.index, e.id, table, jc.direction, jc.offset,
                              jc.offset_applied, float(lo), float(hi)))
    missing = [n for n in rig.joint_names if n not in seen_joints]
    if missing:
        raise ConfigError(path, "joints", f"the rig's joints {missing} have no servo")
    return out


#: Adapter latency [ms] assumed when a config does not state it (an FTDI timer set to 1 ms).
DEFAULT_LATENCY_MS = 1.0


def _check_bus(cfg: HwConfigFile, joints: list[ServoJoint], path: Path, rig: RigModel) -> None:
    """The baud is one the servos have; one cycle fits in the control period."""
    bauds = sorted(BAUD_RATES.values())
    if cfg.baud not in bauds:
        raise ConfigError(path, "baud", f"{cfg.baud} is not a line speed of the servos "
                          f"(valid: {', '.join(str(b) for b in bauds)})")
    tables = [j.table for j in joints]
    try:
        layout = plan_state_layout(tables, cfg.state_read)
    except ConfigError as exc:
        raise ConfigError(path, "state_read", str(exc).split(": ", 1)[-1]) from None
    goal = tables[0].spec(Register.GOAL_POSITION).size
    latency = DEFAULT_LATENCY_MS if cfg.latency_ms is None else cfg.latency_ms
    cycle = cycle_time(len(joints), layout.size, goal, cfg.baud, cfg.return_delay_us, latency)
    rate = cfg.control_rate_hz or rig.control_rate_hz
    budget = CYCLE_SHARE * 1e3 / rate
    if cycle.total_ms > budget:
        field = "control_rate_hz" if cfg.control_rate_hz else "baud"
        raise ConfigError(path, field, f"one cycle takes {cycle.total_ms:.2f} ms at {cfg.baud} "
                          f"baud ({cycle.wire_ms:.2f} ms on the wire, {cycle.return_delay_ms:.2f} "
                          f"ms return delays, {cycle.latency_ms:.2f} ms adapter latency), more "
                          f"than {CYCLE_SHARE:.0%} of the {1e3 / rate:.2f} ms period at {rate:g} "
                          f"Hz; the most this bus allows is "
                          f"{CYCLE_SHARE * 1e3 / cycle.total_ms:.0f} Hz")


def _check_gripper(cfg: HwConfigFile, path: Path, rig: RigModel) -> None:
    g = cfg.gripper
    if g is None:
        return
    if g.effector not in rig.effectors:
        raise ConfigError(path, "gripper.effector", f"no effector {g.effector!r}",
                          choices=rig.effectors)
    gj = rig.effectors[g.effector].gripper_joint
    if gj is None or rig.joint_names[gj] != g.joint:
        raise ConfigError(path, "gripper.joint", f"{g.joint!r} is not the gripper joint of "
                          f"{g.effector} in {rig.path.name}")
    joint = rig.joints[gj]
    for name in ("open", "closed"):
        v = getattr(g, name)
        if not joint.lower <= v <= joint.upper:
            raise ConfigError(path, f"gripper.{name}",
                              f"{v} lies outside [{joint.lower}, {joint.upper}]")
