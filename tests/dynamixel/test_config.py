import copy
from pathlib import Path

import pytest
import yaml

from robodress.errors import ConfigError
from robodress.hal.dynamixel.config import (
    CalibrationFile,
    load_hw_config,
    read_calibration,
    read_hw_config_file,
    write_calibration,
    write_hw_config,
)
from robodress.hal.dynamixel.emulator import Emulator
from robodress.hal.dynamixel.emulator.rig import REFERENCE_CONFIG, specs_for_config

CAL = REFERENCE_CONFIG.parent / "calibration" / "reference_rig.yaml"


@pytest.fixture
def files(tmp_path):
    """Editable copies of the reference config and calibration."""
    (tmp_path / "calibration").mkdir()
    cfg = yaml.safe_load(REFERENCE_CONFIG.read_text())
    cal = yaml.safe_load(CAL.read_text())
    return tmp_path, cfg, cal


def _load(rig, files, cfg=None, cal=None):
    root, cfg0, cal0 = files
    path = root / "rig.yaml"
    path.write_text(yaml.safe_dump(cfg if cfg is not None else cfg0))
    (root / "calibration" / "reference_rig.yaml").write_text(
        yaml.safe_dump(cal if cal is not None else cal0))
    return load_hw_config(path, rig), path


def _error(rig, files, cfg=None, cal=None) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        _load(rig, files, cfg, cal)
    return info.value


def test_reference_config_loads(rig, ref_config):
    assert ref_config.ids == [1, 2, 3, 4, 5, 6, 7, 11, 12, 13, 14, 15, 16]
    assert [j.joint for j in ref_config.joints] == rig.joint_names
    q_min, q_max = ref_config.limits()
    assert q_min[rig.joint_index("l_wrist_roll")] == -2.5
    clamp = ref_config.joints[rig.joint_index("l_clamp")]
    assert clamp.offset_applied == "servo"
    assert clamp.homing_offset == -150 and clamp.host_offset == 0


def test_unknown_model_names_file_field_and_choices(rig, files):
    cfg = copy.deepcopy(files[1])
    cfg["joints"][3]["model"] = "XM430-W999"
    err = _error(rig, files, cfg)
    assert err.field == "joints[3].model" and err.path.name == "rig.yaml"
    assert "XM430-W350" in err.choices and "unknown model" in str(err)


def test_model_disagreeing_with_the_mjcf(rig, files):
    cfg = copy.deepcopy(files[1])
    cfg["joints"][3]["model"] = "XL430-W250"
    assert "says XM430-W350" in str(_error(rig, files, cfg))


def test_duplicate_ids(rig, files):
    cfg = copy.deepcopy(files[1])
    cfg["joints"][5]["id"] = 2
    err = _error(rig, files, cfg)
    assert err.field == "joints[5].id" and "also used by l_shoulder_roll" in str(err)


def test_joint_missing_from_the_mjcf(rig, files):
    cfg = copy.deepcopy(files[1])
    cfg["joints"][0]["joint"] = "l_shoulder_pich"
    err = _error(rig, files, cfg)
    assert err.field == "joints[0].joint" and "l_shoulder_pitch" in err.choices


def test_rig_joint_without_a_servo(rig, files):
    cfg = copy.deepcopy(files[1])
    del cfg["joints"][4]
    err = _error(rig, files, cfg)
    assert err.field == "joints" and "l_wrist_pitch" in str(err)


def test_limits_outside_the_mjcf(rig, files):
    cfg = copy.deepcopy(files[1])
    cfg["joints"][5]["limits"] = [-2.5, 2.7]
    err = _error(rig, files, cfg)
    assert err.field == "joints[5].limits" and "MJCF range" in str(err)


def test_limits_outside_the_servo_range(rig, files):
    cfg, cal = copy.deepcopy(files[1]), copy.deepcopy(files[2])
    cfg["operating_mode"] = "position"
    # With a large host offset the servo's 0..4095 no longer covers the joint's range.
    cal["joints"]["l_shoulder_pitch"]["offset"] = 1500
    err = _error(rig, files, cfg, cal)
    assert err.field == "joints[0].limits" and "servo's range" in str(err)


def test_limits_outside_the_recorded_range(rig, files):
    cal = copy.deepcopy(files[2])
    cal["joints"]["r_elbow"]["range"] = [0.0, 2.0]
    err = _error(rig, files, cal=cal)
    assert err.field == "joints[10].limits" and "recorded" in str(err)


def test_missing_calibration_file(rig, files):
    cfg = copy.deepcopy(files[1])
    cfg["calibration"] = "calibration/other_rig.yaml"
    err = _error(rig, files, cfg)
    assert err.field == "calibration" and "does not exist" in str(err)


def test_joint_missing_from_the_calibration(rig, files):
    cal = copy.deepcopy(files[2])
    del cal["joints"]["l_elbow"]
    err = _error(rig, files, cal=cal)
    assert err.path.name == "reference_rig.yaml" and err.field == "joints.l_elbow"


def test_direction_disagreeing_with_the_calibration(rig, files):
    cfg = copy.deepcopy(files[1])
    cfg["joints"][3]["direction"] = 1
    assert _error(rig, files, cfg).field == "joints[3].direction"


def test_servo_homing_offset_too_large_for_position_mode(rig, files):
    cfg, cal = copy.deepcopy(files[1]), copy.deepcopy(files[2])
    cfg["operating_mode"] = "position"
    cal["joints"]["l_clamp"]["offset"] = 1500
    err = _error(rig, files, cfg, cal)
    assert err.field == "joints.l_clamp.offset" and "1024" in str(err)


def test_schema_errors_name_the_field(rig, files):
    cfg = copy.deepcopy(files[1])
    cfg["safety"]["stop"] = "freeze"
    assert _error(rig, files, cfg).field == "safety.stop"
    cfg = copy.deepcopy(files[1])
    cfg["joints"][2]["id"] = 300
    assert _error(rig, files, cfg).field == "joints[2].id"
    cfg = copy.deepcopy(files[1])
    cfg["bauds"] = 1
    assert _error(rig, files, cfg).field == "bauds"


def test_gripper_must_be_the_effectors_gripper_joint(rig, files):
    cfg = copy.deepcopy(files[1])
    cfg["gripper"]["joint"] = "l_wrist_roll"
    assert _error(rig, files, cfg).field == "gripper.joint"


def test_bad_yaml_and_missing_file(rig, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("port: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        read_hw_config_file(bad)
    with pytest.raises(ConfigError, match="no such"):
        load_hw_config(tmp_path / "nope.yaml", rig)


def test_a_bad_config_touches_no_servo(rig, ref_config, files):
    with Emulator(specs_for_config(ref_config, rig.home), mode="thread") as emu:
        cfg = copy.deepcopy(files[1])
        cfg["port"] = emu.port
        cfg["joints"][1]["id"] = 1
        _error(rig, files, cfg)
        assert emu.stats()["instructions"] == 0


def test_calibration_writer_is_atomic_and_keeps_a_backup(tmp_path):
    cal = read_calibration(CAL)
    target = tmp_path / "calibration" / "rig.yaml"
    write_calibration(target, cal)
    assert read_calibration(target) == cal
    changed = cal.model_copy(deep=True)
    changed.joints["l_elbow"].offset = 77
    write_calibration(target, changed)
    assert read_calibration(target).joints["l_elbow"].offset == 77
    assert read_calibration(Path(str(target) + ".bak")).joints["l_elbow"].offset == -20
    assert sorted(p.name for p in target.parent.iterdir()) == ["rig.yaml", "rig.yaml.bak"]
    assert isinstance(read_calibration(target), CalibrationFile)


def test_hw_config_writer_round_trips(tmp_path):
    cfg = read_hw_config_file(REFERENCE_CONFIG)
    out = write_hw_config(tmp_path / "c.yaml", cfg)
    assert read_hw_config_file(out) == cfg
