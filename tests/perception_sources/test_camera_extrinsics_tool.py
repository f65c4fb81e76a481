"""Camera extrinsics in the twin: a marker rendered on the right paddle; the tool end to end."""

from __future__ import annotations

import json
import os
import sys

import mujoco
import numpy as np
import pytest
import yaml

from robodress.errors import ConfigError, DependencyError
from robodress.hal.dynamixel.config import load_hw_config
from robodress.hal.dynamixel.emulator.rig import REFERENCE_CONFIG
from robodress.hal.sim import SceneParams, build_scene
from robodress.hal.sim.camera import MJ_TO_OPTICAL
from robodress.hal.sim.marker import MarkerScene, add_marker, require_cv2
from robodress.model import MujocoKinematics
from robodress.perception.camera import intrinsics_from_fovy
from robodress.perception.extrinsics import invert, make_transform, pose_error
from robodress.tools import camera_extrinsics as tool

pytest.importorskip("cv2")
W, H = 1280, 720


@pytest.fixture(scope="module")
def marker_scene(rig) -> MarkerScene:
    return add_marker(build_scene(SceneParams(scene="sleeve", n_vertices=200), rig=rig))


@pytest.fixture(scope="module")
def renderer(marker_scene):
    from robodress.hal.sim.gl import OffscreenRenderer

    try:
        r = OffscreenRenderer(marker_scene.scene.model, W, H)
    except DependencyError as exc:
        pytest.skip(f"no offscreen OpenGL here: {exc}")
    yield r
    r.close()


def camera_pose(ms: MarkerScene, data: mujoco.MjData) -> tuple[int, np.ndarray, np.ndarray]:
    cam = ms.scene.model.camera(ms.scene.camera).id
    T = make_transform(data.cam_xmat[cam].reshape(3, 3) @ MJ_TO_OPTICAL, data.cam_xpos[cam])
    return cam, T, intrinsics_from_fovy(W, H, float(ms.scene.model.cam_fovy[cam]))


def test_rendered_marker_is_detected_where_it_is(marker_scene, renderer, rig):
    """Posed kinematically: detection, PnP and the solve against the twin's true poses."""
    ms = marker_scene
    data = ms.scene.make_data()
    cam, T_true, K = camera_pose(ms, data)
    kin = MujocoKinematics(rig)
    targets = tool.suggest_targets(kin, ms.scene.q_start, "r_hand", ms.marker, T_true, K, (W, H),
                                   8, np.random.default_rng(0), avoid=ms.scene.vertices(data))
    assert len(targets) == 8
    samples = []
    for q in targets:
        data.qpos[: rig.nq] = q
        mujoco.mj_forward(ms.scene.model, data)
        det = tool.detect_marker(renderer.rgb(data, cam), K, ms.marker)
        assert det is not None
        # the marker the camera sees is the marker frame the spec declares
        dt, dr = pose_error(det.T_camera_marker, invert(T_true) @ ms.T_world_marker(data))
        assert dt < 0.005 and dr < 1.0
        fk = kin.body_pose(q, "r_hand")
        samples.append(tool.Sample(q, make_transform(fk.R_world_site, fk.p_world), det))
    sol = tool.solve(samples, K, ms.marker)
    assert sol.used == list(range(8)) and sol.rejected == {}
    result = sol.result
    dt, dr = pose_error(result.T_world_camera, T_true)
    assert dt < 0.003 and dr < 0.1
    dt, dr = pose_error(result.T_gripper_marker, ms.T_body_marker)
    assert dt < 0.003 and dr < 0.3
    assert np.all(result.residual_mm < 5.0) and np.all(result.reprojection_px < 1.0)
    # a pose whose corners are off (here shifted by 7 px) is found and left out
    d = samples[2].detection
    bad = samples.copy()
    bad[2] = tool.Sample(samples[2].q, samples[2].T_world_gripper,
                         tool.Detection(d.corners + [6.0, -4.0], d.T_camera_marker, 0.2))
    sol = tool.solve(bad, K, ms.marker)
    assert 2 not in sol.used and "disagrees with the others" in sol.rejected[2]
    assert pose_error(sol.result.T_world_camera, T_true)[0] < 0.003
    # no marker in the picture: nothing detected
    data.qpos[: rig.nq] = ms.scene.q_start
    mujoco.mj_forward(ms.scene.model, data)
    assert tool.detect_marker(renderer.rgb(data, cam), K, ms.marker) is None


def test_sim_mode_end_to_end(renderer, tmp_path, capsys, rig):
    out = tmp_path / "camera.yaml"
    argv = ["--sim", "--n-poses", "6", "--speed", "1.0", "--settle", "0.2", "--json",
            "--out", str(out)]
    assert tool.main(argv) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["detected"] == report["poses"] == 6
    assert report["error_mm"] < 3.0 and report["error_deg"] < 0.2
    assert report["marker_error_mm"] < 3.0
    assert report["residual_mm_max"] < 5.0 and report["problems"] == []
    doc = yaml.safe_load(out.read_text())
    assert np.allclose(doc["camera"]["T_world_camera"], report["T_world_camera"], atol=1e-5)
    assert len(doc["extrinsics"]["residual_mm"]) == 6
    # the written entry is a valid hw_config camera entry
    cfg = yaml.safe_load(REFERENCE_CONFIG.read_text())
    cfg["calibration"] = str((REFERENCE_CONFIG.parent / cfg["calibration"]).resolve())
    cfg["camera"] = doc["camera"]
    hw = tmp_path / "rig.yaml"
    hw.write_text(yaml.safe_dump(cfg))
    loaded = load_hw_config(hw, rig)
    assert np.allclose(loaded.file.camera.T_world_camera, doc["camera"]["T_world_camera"])


def write_plan(tmp_path, data) -> str:
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_plan_errors_name_the_file_and_field(tmp_path, rig, capsys):
    good = {"effector": "r_hand", "marker": {"id": 3, "size_m": 0.05},
            "poses": [{"r_elbow": 1.0, "r_wrist_pitch": 0.2}, {"r_elbow": 1.5}]}
    plan = tool.read_plan(write_plan(tmp_path, good), rig)
    assert plan.marker.marker_id == 3 and plan.marker.body == "r_hand"
    q = tool.plan_targets(plan, rig, rig.home)
    i, j = rig.joint_index("r_elbow"), rig.joint_index("r_wrist_pitch")
    assert q[0][i] == 1.0 and q[1][i] == 1.5 and q[1][j] == 0.2  # unnamed joints carry on
    cases = [
        ({"poses": [{"r_elbo": 1.0}]}, r"poses\[0\]\.r_elbo: no such joint"),
        ({"poses": [{"r_elbow": 9.0}]}, r"poses\[0\]\.r_elbow: 9\.0 is not in \[0\.000, 2\.400\]"),
        ({"effector": "foot", "poses": [{"r_elbow": 1.0}]}, "effector: no effector 'foot'"),
        ({"marker": {"size": 1}, "poses": [{"r_elbow": 1.0}]}, "marker: keys are"),
        ({"poses": "none"}, "poses: the plan needs a list"),
    ]
    for data, match in cases:
        with pytest.raises(ConfigError, match=match) as info:
            tool.read_plan(write_plan(tmp_path, data), rig)
        assert "plan.yaml" in str(info.value)
    assert tool.main(["--sim", "--poses", write_plan(tmp_path, cases[0][0])]) == 2
    assert "poses[0].r_elbo" in capsys.readouterr().err
    assert tool.main([]) == 2
    assert "either --sim or --hw" in capsys.readouterr().err
    with pytest.raises(ConfigError, match=r"poses\[0\]: the rig collides with itself"):
        q_bad = rig.home.copy()
        q_bad[rig.joint_index("r_shoulder_roll")] = -0.6
        q_bad[rig.joint_index("r_shoulder_yaw")] = 1.5
        q_bad[rig.joint_index("r_elbow")] = 2.4
        tool.check_targets(MujocoKinematics(rig), [q_bad])


def test_missing_opencv_names_the_camera_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(DependencyError, match=r'pip install "robodress\[camera\]"'):
        require_cv2()
    assert tool.main(["--sim"]) == 1
    assert "robodress[camera]" in capsys.readouterr().err


def test_hardware_procedure_on_emulated_servos(marker_scene, renderer, rig, tmp_path):
    """The hardware path (Dynamixel backend, planned moves, measured joints) on emulated
    servos; the camera is the twin rendering the rig at the servos' measured pose."""
    from robodress.hal.dynamixel.emulator.rig import emulated_backend

    ms = marker_scene
    data = ms.scene.make_data()
    cam, T_true, K = camera_pose(ms, data)
    kin = MujocoKinematics(rig)
    # the twin's software renderer takes longer than a camera read (a slower watchdog), and
    # shares two cores with the emulated bus (more timeout slack, more failed cycles allowed)
    cfg = yaml.safe_load(REFERENCE_CONFIG.read_text())
    cfg["calibration"] = str((REFERENCE_CONFIG.parent / cfg["calibration"]).resolve())
    cfg["safety"].update(watchdog_ms=1000, max_failed_cycles=20)
    hw = tmp_path / "rig.yaml"
    hw.write_text(yaml.safe_dump(cfg))
    backend, emu = emulated_backend(rig, hw, q=ms.scene.q_start, mode="process", slack_ms=20.0)
    rng = np.random.default_rng(3)
    # within the backend's limits: the calibrated ranges are tighter than the rig's
    targets = tool.suggest_targets(kin, ms.scene.q_start, "r_hand", ms.marker, T_true, K, (W, H),
                                   8, rng, avoid=ms.scene.vertices(data), limits=backend.limits)

    def grab() -> tuple[np.ndarray, np.ndarray]:
        data.qpos[: rig.nq] = backend.read_state().q
        mujoco.mj_forward(ms.scene.model, data)
        return renderer.rgb(data, cam), K

    try:
        with backend:
            samples, _ = tool.take_samples(backend, grab, targets, kin, "r_hand", ms.marker, rng,
                                           settle_s=0.1)
            beyond, elbow = targets[0].copy(), rig.joint_index("r_elbow")
            beyond[elbow] = backend.limits.q_max[elbow] + 0.1
            with pytest.raises(ConfigError, match="outside this backend's joint limits: r_elbow"):
                tool.move_to(backend, beyond, rig.effector("r_hand").chain, rng)
    finally:
        emu.stop()
    # the pose search does not test occlusion (here the arm's own links hide one marker)
    assert sum(s.detection is not None for s in samples) >= 6
    reached = np.array([s.q for s in samples]) - np.array(targets)
    assert np.abs(reached).max() < 0.02
    sol = tool.solve(samples, K, ms.marker)
    dt, dr = pose_error(sol.result.T_world_camera, T_true)
    assert dt < 0.003 and dr < 0.1


@pytest.mark.hardware
@pytest.mark.skipif(
    not (os.environ.get("ROBODRESS_HW_CONFIG") and os.environ.get("ROBODRESS_EXTRINSICS_PLAN")),
    reason="needs the rig (ROBODRESS_HW_CONFIG), a plan (ROBODRESS_EXTRINSICS_PLAN) and an OAK",
)
def test_extrinsics_on_the_rig(tmp_path, capsys):
    argv = ["--hw", os.environ["ROBODRESS_HW_CONFIG"], "--poses",
            os.environ["ROBODRESS_EXTRINSICS_PLAN"], "--yes", "--json",
            "--out", str(tmp_path / "camera.yaml")]
    if os.environ.get("ROBODRESS_PORT"):
        argv += ["--port", os.environ["ROBODRESS_PORT"]]
    assert tool.main(argv) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(report["used"]) >= 4 and report["residual_mm_max"] < 10.0
    assert (tmp_path / "camera.yaml").is_file()


def test_hardware_mode_without_an_oak_stops_before_moving(tmp_path, rig, capsys):
    dai = pytest.importorskip("depthai")
    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK is connected")
    from robodress.hal.dynamixel.emulator import Emulator
    from robodress.hal.dynamixel.emulator.rig import specs_for_config

    config = load_hw_config(REFERENCE_CONFIG, rig)
    plan = write_plan(tmp_path, {"poses": [{"r_elbow": 1.0}, {"r_elbow": 1.4}, {"r_elbow": 0.8}]})
    with Emulator(specs_for_config(config, rig.home), mode="thread") as emu:
        argv = ["--hw", str(REFERENCE_CONFIG), "--port", emu.port, "--poses", plan, "--yes"]
        assert tool.main(argv) == 1
        assert "no OAK device found" in capsys.readouterr().err
        emu.sync()
        assert all(emu.get(i, "Torque Enable") == 0 for i in config.ids)
    assert tool.main(["--hw", str(REFERENCE_CONFIG)]) == 2
    assert "pass --poses" in capsys.readouterr().err
