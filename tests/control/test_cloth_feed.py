"""The camera cloth feed in the twin: frames at the camera's rate, grips followed, staleness."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.control.cloth_feed import twin_cloth_feed
from robodress.control.tasks import CameraSpec, MarkerSpec
from robodress.hal.sim import SceneParams, SimBackend, build_scene
from robodress.model import MujocoKinematics
from robodress.perception.estimator import StaleEstimateError


def _tick(backend, feed, q, estimates: list):
    """Send ``q``, step the twin one tick, tick the feed; keep a new estimate. The state."""
    backend.send_positions(q)
    backend.wait_for_tick()
    state = backend.read_state()
    estimate = feed.tick(state.stamp, state.q, backend.gripped)
    if estimate is not None:
        estimates.append(estimate)
    return state


@pytest.fixture(scope="module")
def scene(rig):
    return build_scene(SceneParams(scene="sleeve", n_vertices=500), rig=rig)


def test_feed_reads_at_the_camera_rate_and_flags_stale_estimates(rig, scene):
    backend = SimBackend(scene)
    with backend:
        kin = MujocoKinematics(rig)
        spec = CameraSpec(fps=25.0, noise=False, render="cpu")
        feed = twin_cloth_feed(spec, backend, kin, [], np.random.default_rng(0))
        read = []
        for _ in range(10):  # 0.2 s at 50 Hz
            backend.send_positions(backend.read_state().q)
            backend.wait_for_tick()
            state = backend.read_state()
            read.append(feed.tick(state.stamp, state.q, backend.gripped) is not None)
            obs = feed()
            assert obs.source == "camera" and obs.confidence is not None
            assert state.stamp - obs.stamp <= feed.max_age + 1e-9
        # The first tick reads at once, then one frame per 40 ms: 0.02, 0.04, 0.08, ..., 0.20 s.
        assert read == [True, True, False, True, False, True, False, True, False, True]
        assert feed.estimator.gripping == ["l_clamp"]  # the scene's grip is pinned
        truth = backend.cloth_observation().vertices
        err = np.linalg.norm(feed().vertices - truth, axis=1)
        assert np.median(err) < 0.03  # a still sleeve stays where it hangs
        # No frame for longer than a period plus a tick: the estimate is refused.
        feed.tick(state.stamp + 0.001, state.q, backend.gripped)
        feed._now = state.stamp + feed.max_age + 0.05
        with pytest.raises(StaleEstimateError):
            feed()
        # A release unpins the clamp's vertices.
        feed.tick(state.stamp + 0.002, state.q, {})
        assert feed.estimator.gripping == []


def _one_twin_frame(scene):
    """One noiseless depth frame of the settled scene, its joint state and garment."""
    with SimBackend(scene) as backend:
        frames = [backend.depth_camera(mode="cpu").read()]
        return frames, backend.read_state().q, backend.cloth_observation().vertices


class ReplayCamera:
    """Replays recorded twin frames at a fixed rate, stamped on the monotonic clock."""

    frame_id = "replay"

    def __init__(self, frames, period: float) -> None:
        self.frames, self.period, self.k = frames, period, 0
        self.pause = False
        self.fail: Exception | None = None
        self.closed = False

    def read(self):
        import dataclasses
        import time

        time.sleep(self.period)
        while self.pause:
            time.sleep(0.005)
        if self.fail is not None:
            raise self.fail
        frame = self.frames[self.k % len(self.frames)]
        self.k += 1
        return dataclasses.replace(frame, stamp=time.monotonic())

    def close(self) -> None:
        self.closed = True


def test_the_task_cameras_grip_follow_reaches_the_estimator(rig, scene):
    backend = SimBackend(scene)
    with backend:
        spec = CameraSpec(noise=False, grip_follow=0.3)
        feed = twin_cloth_feed(spec, backend, MujocoKinematics(rig), [], np.random.default_rng(0))
        assert feed.estimator.settings.grip_follow == 0.3
        assert feed.estimator.settings.stride == spec.stride


def test_threaded_feed_publishes_fresh_estimates_and_goes_stale_when_the_camera_stops(rig, scene):
    import time

    from robodress.control.cloth_feed import ThreadedCameraClothFeed
    from robodress.errors import HardwareError
    from robodress.perception.estimator import ClothEstimator

    frames, q, start = _one_twin_frame(scene)
    replay = ReplayCamera(frames, period=1 / 30)
    estimator = ClothEstimator(scene.garment, start, stamp=time.monotonic())
    grips = lambda eff, feat: scene.grip(eff, feat).vertices  # noqa: E731
    feed = ThreadedCameraClothFeed(
        replay, estimator, MujocoKinematics(rig), [], grips, period=1 / 30, tick=0.02
    )
    with feed:
        deadline = time.monotonic() + 10.0
        while feed.stats.frames < 5 and time.monotonic() < deadline:
            feed.tick(time.monotonic(), q, {"l_clamp": "armhole"})
            time.sleep(0.02)
        obs = None
        while obs is None and time.monotonic() < deadline:  # fresh right after a fit
            try:
                obs = feed()
            except StaleEstimateError:
                time.sleep(0.002)
        assert obs is not None and obs.source == "camera"
        assert feed.stats.frames >= 5 and feed.estimator.gripping == ["l_clamp"]
        err = np.linalg.norm(obs.vertices - start, axis=1)
        assert np.median(err) < 0.03
        replay.pause = True  # the camera stops delivering
        time.sleep(3 * feed.max_age)
        with pytest.raises(StaleEstimateError):
            feed()
        replay.fail = HardwareError("OAK unplugged")
        replay.pause = False
        time.sleep(0.2)
        assert isinstance(feed.error, HardwareError)
        with pytest.raises(StaleEstimateError, match="unplugged"):
            feed()
    assert replay.closed


def test_the_task_cameras_physics_prior_follows_the_twin_and_is_timed(rig, scene):
    """With ``prior_vertices`` the feed steps a coarse flex with the robot; its motion
    starts each fit and the fit corrects it, and the frame's timings say what it cost."""
    backend = SimBackend(scene)
    with backend:
        spec = CameraSpec(fps=25.0, noise=False, prior_vertices=120, prior_gain=0.3)
        feed = twin_cloth_feed(spec, backend, MujocoKinematics(rig), [], np.random.default_rng(0))
        assert feed.prior is not None and feed.prior_gain == 0.3
        assert len(feed.prior.vertices()) < scene.garment.n_vertices
        estimates = []
        start = feed.prior.vertices()
        q = backend.read_state().q.copy()
        shoulder = rig.joint_index("l_shoulder_pitch")
        for _ in range(10):  # the clamp swings the sleeve
            q[shoulder] += 0.01
            state = _tick(backend, feed, q, estimates)
        assert feed.prior.gripping == ["l_clamp"]
        assert abs(feed.prior.stamp - state.stamp) <= feed.prior.dt + 1e-9
        pin = feed.prior._pins["l_clamp"]
        T = feed._pose(state.q, "l_clamp")
        held = pin.local @ T[:3, :3].T + T[:3, 3]
        assert np.allclose(feed.prior.vertices()[pin.vertex_ids], held, atol=2e-4)
        assert np.linalg.norm(held - start[pin.vertex_ids], axis=1).min() > 0.005
        assert all("prior" in e.timings and e.timings["prior"] > 0 for e in estimates)
        assert len(feed.stats.prior_ms) == len(estimates)
        assert "prior_ms_median" in feed.stats.to_json()
        truth = backend.cloth_observation().vertices
        assert np.median(np.linalg.norm(feed().vertices - truth, axis=1)) < 0.03
        feed.tick(state.stamp + 0.002, state.q, {})
        assert feed.prior.gripping == []


def test_a_prior_without_the_start_joint_state_is_refused(rig, scene):
    from robodress.control.cloth_feed import CameraClothFeed

    backend = SimBackend(scene)
    with backend:
        start = backend.cloth_observation()
        spec = CameraSpec(noise=False, prior_vertices=120)
        with pytest.raises(ValueError, match="joint positions"):
            CameraClothFeed.for_scene(
                backend.depth_camera(mode="cpu"),
                scene,
                start.vertices,
                start.stamp,
                spec,
                MujocoKinematics(rig),
                [],
                backend.control_dt,
            )


def test_the_threaded_feed_steps_its_prior_on_the_worker_with_its_own_kinematics(rig, scene):
    """On hardware the worker steps the prior to each frame's time before the fit; the
    feed's kinematics is not the caller's (one MjData must not serve two threads)."""
    import time

    from robodress.control.cloth_feed import ThreadedCameraClothFeed

    frames, q, start = _one_twin_frame(scene)
    kin = MujocoKinematics(rig)
    spec = CameraSpec(fps=30.0, noise=False, prior_vertices=120, prior_gain=0.3)
    t0 = time.monotonic()
    feed = ThreadedCameraClothFeed.for_scene(
        ReplayCamera(frames, period=1 / 30), scene, start, t0, spec, kin, [], 0.02, q=q
    )
    assert feed.kin is not kin and feed.prior is not None
    with feed:
        deadline = time.monotonic() + 10.0
        while len(feed.stats.prior_ms) < 5 and time.monotonic() < deadline:
            feed.tick(time.monotonic(), q, {"l_clamp": "armhole"})
            time.sleep(0.02)
    assert len(feed.stats.prior_ms) >= 5 and feed.error is None
    assert feed.prior.gripping == ["l_clamp"]
    assert feed.prior.stamp - t0 > 4 / 30 - feed.prior.dt  # stepped along with the frames
    assert np.median(np.linalg.norm(feed.last.vertices - start, axis=1)) < 0.03


def test_the_task_cameras_dots_reach_the_image_and_pin_their_vertices(rig, scene):
    """With ``markers`` the twin paints dots, frames carry a colour image and the fit
    is told where the dots it matched are: they count as seen (confidence 1)."""
    backend = SimBackend(scene)
    with backend:
        spec = CameraSpec(noise=True, markers=MarkerSpec(spacing=0.05, radius=0.015))
        feed = twin_cloth_feed(spec, backend, MujocoKinematics(rig), [], np.random.default_rng(0))
        layout = feed.estimator.markers
        assert layout is not None and layout.n_markers > 10
        q = backend.read_state().q.copy()
        estimates = []
        for _ in range(6):
            _tick(backend, feed, q, estimates)
        assert estimates and all("markers" in e.timings for e in estimates)
        found, matched = feed.estimator.last_dots
        assert found >= matched >= 3
        assert feed.camera.read().image is not None
        truth = backend.cloth_observation().vertices
        est = feed()
        assert np.median(np.linalg.norm(est.vertices - truth, axis=1)) < 0.02


def test_with_markers_switches_a_tasks_dots():
    from robodress.control.tasks import load_task, with_markers

    task = load_task("sleeve")
    on = with_markers(task, True)
    assert on.camera.markers == MarkerSpec()
    assert with_markers(on, False).camera.markers is None
    assert with_markers(task, None) is task
