"""robodress-setup-servo: one servo's id and baud, with confirmation and a dry run."""

import json

from robodress.hal.dynamixel.emulator import Emulator, ServoSpec
from robodress.tools.setup_servo import main

from .conftest import FAST


def new_servo():
    """A servo fresh from the box: id 1 at 57600 baud."""
    return Emulator([ServoSpec(1, "XM430-W350", baud_code=1)], mode="thread")


ARGS = ["--baud", "57600,1000000", "--max-id", "4", *FAST]


def test_sets_id_and_baud_with_yes(capsys):
    with new_servo() as emu:
        rc = main(
            [
                "--port",
                emu.port,
                *ARGS,
                "--new-id",
                "14",
                "--new-baud",
                "1000000",
                "--yes",
                "--json",
            ]
        )
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert rc == 0 and out["written"]
        assert out["found"] == {"id": 1, "model": "XM430-W350", "firmware": 48, "baud": 57600}
        assert out["after"]["id"] == 14 and out["after"]["baud"] == 1_000_000
        assert emu.ids() == [14]
        assert emu.get(14, "Baud Rate") == 3 and emu.get(14, "Torque Enable") == 0


def test_dry_run_and_a_no_answer_write_nothing(capsys, monkeypatch):
    with new_servo() as emu:
        assert main(["--port", emu.port, *ARGS, "--new-id", "5", "--dry-run"]) == 0
        text = capsys.readouterr().out
        assert "servo id 1 (XM430-W350, firmware 48) at 57600 baud -> id 5 at 57600" in text
        assert "dry run: nothing written" in text
        monkeypatch.setattr("builtins.input", lambda _prompt: "n")
        assert main(["--port", emu.port, *ARGS, "--new-id", "5"]) == 1
        assert "aborted" in capsys.readouterr().out
        assert emu.ids() == [1] and emu.get(1, "Baud Rate") == 1
        monkeypatch.setattr("builtins.input", lambda _prompt: "y")
        assert main(["--port", emu.port, *ARGS, "--new-id", "5"]) == 0
        assert emu.ids() == [5]


def test_refuses_when_not_alone_or_the_id_is_taken(capsys):
    specs = [ServoSpec(1, "XM430-W350", baud_code=1), ServoSpec(2, "XL430-W250", baud_code=1)]
    with Emulator(specs, mode="thread") as emu:
        assert main(["--port", emu.port, *ARGS, "--new-id", "3", "--yes"]) == 1
        assert "2 servos answer" in capsys.readouterr().err
        assert (
            main(
                [
                    "--port",
                    emu.port,
                    "--baud",
                    "57600",
                    "--id",
                    "1",
                    "--new-id",
                    "2",
                    "--yes",
                    *FAST,
                ]
            )
            == 1
        )
        assert "already taken" in capsys.readouterr().err
        assert (
            main(
                [
                    "--port",
                    emu.port,
                    "--baud",
                    "57600",
                    "--id",
                    "1",
                    "--new-id",
                    "9",
                    "--yes",
                    *FAST,
                ]
            )
            == 0
        )
        assert emu.ids() == [2, 9]
    assert main(["--port", "/dev/null", "--new-baud", "12345"]) == 2
