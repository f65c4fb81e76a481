"""Fixtures: the reference rig's servos on an emulated bus, and configs pointed at it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from robodress.hal.dynamixel.config import load_hw_config
from robodress.hal.dynamixel.emulator import Emulator
from robodress.hal.dynamixel.emulator.rig import REFERENCE_CONFIG, specs_for_config

#: Timeout options for tools talking to an emulator thread in this process.
FAST = ["--latency-ms", "0.5", "--slack-ms", "20"]


def config_copy(tmp_path: Path, port: str, **changes) -> Path:
    """The reference hw_config and its calibration copied to ``tmp_path``, port replaced."""
    cfg = yaml.safe_load(REFERENCE_CONFIG.read_text())
    cal_src = REFERENCE_CONFIG.parent / cfg["calibration"]
    cal_dst = tmp_path / "calibration" / cal_src.name
    cal_dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(cal_src, cal_dst)
    cfg["calibration"] = f"calibration/{cal_src.name}"
    cfg["port"] = port
    cfg.update(changes)
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


@pytest.fixture(scope="session")
def ref_config(rig):
    return load_hw_config(REFERENCE_CONFIG, rig)


@pytest.fixture
def rig_bus(rig, ref_config):
    """The reference rig's 13 servos at home on an emulated bus (a thread)."""
    with Emulator(specs_for_config(ref_config, rig.home), mode="thread") as emu:
        yield emu


@pytest.fixture
def hw(tmp_path, rig_bus):
    """A copy of the reference hw_config pointed at ``rig_bus``."""
    return config_copy(tmp_path, rig_bus.port)
