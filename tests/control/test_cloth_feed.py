"""The camera cloth feed in the twin: frames at the camera's rate, grips followed, staleness."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.control.cloth_feed import twin_cloth_feed
from robodress.control.tasks import CameraSpec
from robodress.hal.sim import SceneParams, SimBackend, build_scene
from robodress.model import MujocoKinematics
from robodress.perception.estimator import StaleEstimateError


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
