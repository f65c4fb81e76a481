"""robodress-scan against the emulated bus: ids, models, firmware, bauds, config comparison."""

import json

import pytest
import yaml
from dynamixel_sdk import COMM_RX_CORRUPT

from robodress.hal.dynamixel.bus import DynamixelBus, PingInfo
from robodress.hal.dynamixel.config import read_hw_config_file
from robodress.hal.dynamixel.emulator import Emulator, ServoSpec
from robodress.tools.scan import (
    ScanReport,
    _duplicates,
    compare_with_config,
    main,
    ping_result,
    scan_bus,
)

from .conftest import FAST, config_copy


def last_json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_json_lists_exactly_the_emulated_servos_at_their_baud(rig_bus, hw, ref_config, capsys):
    assert main(["--hw", str(hw), "--max-id", "20", "--json", *FAST]) == 0
    out = last_json(capsys)
    expected = sorted((j.dxl_id, j.table.model, 1_000_000) for j in ref_config.joints)
    assert sorted((s["id"], s["model"], s["baud"]) for s in out["servos"]) == expected
    assert {s["firmware"] for s in out["servos"]} == {48}
    assert out["bauds"] == [57600, 115200, 1000000, 2000000, 3000000, 4000000]
    assert out["ok"] and out["compared_with_config"]
    assert not (out["missing"] or out["extra"] or out["duplicates"] or out["wrong_baud"])
    assert out["seconds"] < 3.0


def test_mixed_bauds_and_a_config_mismatch(tmp_path, capsys):
    specs = [
        ServoSpec(1, "XM540-W270", baud_code=1),
        ServoSpec(2, "XM430-W350", baud_code=3),
        ServoSpec(9, "XL430-W250", baud_code=6),
        ServoSpec(3, "XM540-W270", baud_code=3),
    ]
    with Emulator(specs, mode="thread") as emu:
        hw = config_copy(tmp_path, emu.port)
        rc = main(
            [
                "--hw",
                str(hw),
                "--baud",
                "57600,1000000",
                "--baud",
                "4000000",
                "--max-id",
                "12",
                "--json",
                *FAST,
            ]
        )
    out = last_json(capsys)
    assert rc == 1 and not out["ok"]
    assert sorted((s["id"], s["baud"]) for s in out["servos"]) == [
        (1, 57600),
        (2, 1000000),
        (3, 1000000),
        (9, 4000000),
    ]
    assert [w["id"] for w in out["wrong_baud"]] == [1]
    assert out["wrong_baud"][0]["found"] == [57600]
    assert {(w["id"], w["found"], w["expected"]) for w in out["wrong_model"]} == {
        (2, "XM430-W350", "XM540-W270"),
        (3, "XM540-W270", "XM430-W350"),
    }
    assert [s["id"] for s in out["extra"]] == [9]
    assert sorted(m["id"] for m in out["missing"]) == [4, 5, 6, 7, 11, 12, 13, 14, 15, 16]


def test_garbled_replies_are_flagged_as_a_shared_id(rig_bus, hw, ref_config, capsys):
    with DynamixelBus(rig_bus.port, latency_ms=0.5, slack_ms=4.0) as bus:
        found, garbled = scan_bus(bus, [1_000_000], max_id=6)
        assert {1, 2, 3, 4, 5, 6} <= {f.dxl_id for f in found} and garbled == []
        rig_bus.set_faults(corrupt_rate=1.0)  # what two servos answering at once look like
        assert ping_result(bus, 5) == COMM_RX_CORRUPT
    assert main(["--hw", str(hw), "--baud", "1000000", "--max-id", "20", "--json", *FAST]) == 1
    out = last_json(capsys)
    # A corrupted length byte reads as a timeout, not as a corrupt packet: most ids, not all.
    assert out["servos"] == [] and set(out["duplicates"]) <= set(ref_config.ids)
    assert len(out["duplicates"]) >= 10
    assert {g["baud"] for g in out["garbled"]} == {1_000_000}


def test_duplicates_across_bauds_and_human_output(rig_bus, capsys):
    report = ScanReport(
        "p", [57600, 1_000_000], [PingInfo(4, 1020, 48, 57600), PingInfo(4, 1020, 48, 1_000_000)]
    )
    assert _duplicates(report.servos, []) == [4]
    assert main(["--port", rig_bus.port, "--baud", "1000000", "--max-id", "8", *FAST]) == 0
    text = capsys.readouterr().out
    assert "id   7  XL430-W250   firmware  48  at 1000000 baud" in text


def test_compare_needs_only_the_schema(tmp_path, rig_bus):
    hw = config_copy(tmp_path, rig_bus.port)
    cfg = yaml.safe_load(hw.read_text())
    cfg["calibration"] = "calibration/not_yet.yaml"  # a new rig: no calibration yet
    hw.write_text(yaml.safe_dump(cfg))
    report = ScanReport("p", [1_000_000], [PingInfo(1, 1120, 48, 1_000_000)])
    compare_with_config(report, read_hw_config_file(hw))
    assert len(report.missing) == 12 and not report.wrong_model and not report.ok


def test_nothing_found_and_a_missing_port_fail(rig_bus, capsys):
    assert main(["--port", rig_bus.port, "--baud", "57600", "--max-id", "4", *FAST]) == 1
    assert "no servo answered" in capsys.readouterr().out
    assert main(["--port", "/dev/does-not-exist", "--baud", "57600"]) == 1
    with pytest.raises(SystemExit):
        main(["--baud", "12345"])


def test_the_console_script_prints_json_as_its_last_line(rig, ref_config, tmp_path):
    import subprocess
    import sys

    from robodress.hal.dynamixel.emulator.rig import specs_for_config

    with Emulator(specs_for_config(ref_config, rig.home), mode="process") as emu:
        hw = config_copy(tmp_path, emu.port)
        cmd = [
            sys.executable,
            "-m",
            "robodress.tools.scan",
            "--hw",
            str(hw),
            "--baud",
            "57600,1000000",
            "--max-id",
            "20",
            "--json",
            *FAST,
        ]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert sorted(s["id"] for s in out["servos"]) == sorted(ref_config.ids)
    assert {s["baud"] for s in out["servos"]} == {ref_config.file.baud}


def test_two_servos_on_one_id_are_named_as_duplicates(rig, ref_config, tmp_path, capsys):
    from robodress.hal.dynamixel.emulator.rig import specs_for_config

    # A new XL430 left on id 5 beside the rig's XM430 there, and a second XM430 on id 12
    # (same model and firmware: the ping replies agree, the positions do not).
    specs = specs_for_config(ref_config, rig.home)
    specs += [ServoSpec(5, "XL430-W250", 100), ServoSpec(12, "XM540-W270", 3900)]
    with Emulator(specs, mode="thread") as emu:
        hw = config_copy(tmp_path, emu.port)
        argv = ["--hw", str(hw), "--baud", "1000000", "--max-id", "20", *FAST]
        assert main([*argv, "--json"]) == 1
        out = last_json(capsys)
        assert out["duplicates"] == [5, 12] and not out["ok"]
        assert out["extra"] == [] and out["missing"] == [] and out["wrong_model"] == []
        assert main(argv) == 1
    text = capsys.readouterr().out
    assert "duplicate id 5: two servos answer to it" in text
    assert "duplicate id 12: two servos answer to it" in text
    assert "extra" not in text and "missing" not in text


def test_a_shared_id_is_found_without_a_config(capsys):
    specs = [ServoSpec(1, "XM430-W350", 1000), ServoSpec(1, "XM430-W350", 3000),
             ServoSpec(2, "XM430-W350", 2000)]
    with Emulator(specs, mode="thread") as emu:
        argv = ["--port", emu.port, "--baud", "1000000", "--max-id", "5", "--json", *FAST]
        assert main(argv) == 1
    out = last_json(capsys)
    assert out["duplicates"] == [1] and {s["id"] for s in out["servos"]} == {1, 2}
