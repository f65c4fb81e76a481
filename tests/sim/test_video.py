"""Watching a twin run: MP4 offscreen, the Studio web viewer on loopback, no display."""

from __future__ import annotations

import logging
import socket
import urllib.request

import numpy as np
import pytest

from robodress.errors import DependencyError
from robodress.hal.sim import SimBackend
from robodress.hal.sim.gl import open_gl
from robodress.hal.sim.video import VideoRecorder
from robodress.hal.sim.viewers import PassiveViewer, StudioViewer


def _gl_or_skip() -> None:
    try:
        open_gl(32, 32).free()
    except DependencyError as exc:
        pytest.skip(f"no GL backend: {exc}")


def test_mp4_is_written_offscreen(sleeve_scene, tmp_path):
    _gl_or_skip()
    import imageio.v2 as imageio

    path = tmp_path / "run.mp4"
    rec = VideoRecorder(path, fps=25, width=320, height=240)
    with SimBackend(sleeve_scene, video=rec) as robot:
        for _ in range(10):  # 0.2 s of sim time: frames at 0, 0.04, ... 0.2 s
            robot.wait_for_tick()
    assert not robot.connected and rec.frames == 6
    reader = imageio.get_reader(str(path), format="FFMPEG")
    assert reader.count_frames() == 6
    last = reader.get_data(5)
    assert last.shape == (240, 320, 3)
    assert np.std(last) > 5  # a scene, not a blank frame
    reader.close()


def test_no_gl_means_one_message_and_the_run_goes_on(sleeve_scene, tmp_path, monkeypatch, caplog):
    import robodress.hal.sim.video as video

    def no_gl(*args, **kwargs):
        raise DependencyError("no OpenGL backend (test)")

    monkeypatch.setattr(video, "OffscreenRenderer", no_gl)
    rec = VideoRecorder(tmp_path / "none.mp4")
    with caplog.at_level(logging.WARNING, logger="robodress.hal.sim.video"):
        with SimBackend(sleeve_scene, video=rec) as robot:
            for _ in range(5):
                robot.wait_for_tick()
    assert robot.data.time > 0.09
    assert len([r for r in caplog.records if "no video" in r.message]) == 1
    assert not (tmp_path / "none.mp4").exists()


def test_passive_viewer_without_display_lets_the_run_go_on(sleeve_scene, monkeypatch, caplog):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    viewer = PassiveViewer()
    with caplog.at_level(logging.WARNING, logger="robodress.hal.sim.viewers"):
        with SimBackend(sleeve_scene, video=viewer) as robot:
            for _ in range(3):
                robot.wait_for_tick()
    assert not viewer.enabled
    assert len([r for r in caplog.records if "no display" in r.message]) == 1


def test_studio_web_viewer_is_bound_to_loopback(sleeve_scene):
    pytest.importorskip("mujoco.studio.launch_web")
    viewer = StudioViewer(port=0)
    with SimBackend(sleeve_scene, video=viewer) as robot:
        robot.wait_for_tick()
        assert viewer.enabled and viewer.url is not None
        with urllib.request.urlopen(viewer.url, timeout=10) as page:
            assert page.status == 200
        # not reachable on another interface address of this host
        addrs = {a[4][0] for a in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)}
        for addr in addrs - {"127.0.0.1"}:
            with pytest.raises(OSError):
                socket.create_connection((addr, viewer.port), timeout=1).close()
        robot.wait_for_tick()
    viewer.close()


def test_the_video_draws_the_robot_grey_and_leaves_cloth_and_body_alone(assist_scene):
    from robodress.hal.sim.video import LIMB_CAPSULE_GROUP, ROBOT_RGBA, video_model

    m = assist_scene.model
    before = m.geom_rgba.copy()
    v = video_model(m)
    robot = (m.geom_group == LIMB_CAPSULE_GROUP) & (m.geom_bodyid != 0)
    body = (m.geom_group == LIMB_CAPSULE_GROUP) & (m.geom_bodyid == 0)
    assert robot.sum() > 5 and body.sum() >= 5  # the rig's capsules; the mannequin's parts
    np.testing.assert_allclose(v.geom_rgba[robot], np.tile(ROBOT_RGBA, (robot.sum(), 1)))
    np.testing.assert_array_equal(v.geom_rgba[~robot], before[~robot])
    np.testing.assert_array_equal(v.flex_rgba, m.flex_rgba)  # the cloth keeps its blue
    assert np.abs(np.asarray(ROBOT_RGBA[:3]) - m.flex_rgba[0, :3]).max() > 0.2
    np.testing.assert_array_equal(m.geom_rgba, before)  # the twin's own model is untouched
