"""`robodress info` and its error cases, run as a user would (a subprocess)."""

from __future__ import annotations

import subprocess
import sys

import pytest


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "robodress.cli", *args], capture_output=True, text=True, timeout=60
    )


def test_version():
    out = run("--version")
    assert out.returncode == 0 and out.stdout.startswith("robodress ")


def test_info_lists_joints_effectors_and_spheres():
    out = run("info")
    assert out.returncode == 0, out.stderr
    assert "r_elbow" in out.stdout and "XM430-W350" in out.stdout
    assert "r_hand" in out.stdout and "l_clamp" in out.stdout
    assert "pairs checked" in out.stdout


@pytest.mark.parametrize("content", [None, "<mujoco><worldbody><body></mujoco>"])
def test_info_errors_name_the_file_and_exit_2(tmp_path, content):
    path = tmp_path / "rig.xml"
    if content is not None:
        path.write_text(content)
    out = run("info", str(path))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0]
