"""The cloth estimator: bad frames, pins, staleness, and the twin end to end."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.errors import ConfigError, RobodressError, UnknownNameError
from robodress.hal.sim import SimBackend
from robodress.perception.camera import DepthFrame
from robodress.perception.estimator import (
    ClothEstimator,
    EstimatorSettings,
    StaleEstimateError,
)
from robodress.perception.visibility import visible_vertices

from .conftest import HEIGHT, WIDTH, bend, render, world


@pytest.fixture()
def estimator(sleeve):
    return ClothEstimator(sleeve, world(sleeve.vertices), stamp=0.0)


def _pose(R=None, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.eye(3) if R is None else R
    T[:3, 3] = t
    return T


def test_a_good_frame_updates_the_estimate(estimator, sleeve, camera):
    K, T = camera
    target = world(bend(sleeve.vertices, 0.2))
    est = estimator.update(render(K, T, target, sleeve.faces, stamp=0.04), [], {})
    assert est.ok and est.reason == "" and est.stamp == 0.04
    assert est.n_points > 500
    assert set(est.timings) == {"points", "segmentation", "registration", "total"}
    assert est.vertices.shape == (sleeve.n_vertices, 3)
    before = np.linalg.norm(world(sleeve.vertices) - target, axis=1).mean()
    assert np.linalg.norm(est.vertices - target, axis=1).mean() < 0.5 * before


def test_bad_frames_are_rejected_and_the_estimate_is_held(estimator, sleeve, camera):
    K, T = camera
    good = estimator.update(render(K, T, world(sleeve.vertices), sleeve.faces, 0.04), [], {})
    empty = DepthFrame(np.zeros((HEIGHT, WIDTH), np.float32), K, T, 0.08, "test")
    small = DepthFrame(np.ones((HEIGHT // 2, WIDTH // 2), np.float32), K, T, 0.12, "test")
    T_nan = T.copy()
    T_nan[2, 3] = np.nan
    bad_pose = DepthFrame(np.ones((HEIGHT, WIDTH), np.float32), K, T_nan, 0.16, "test")
    old = render(K, T, world(sleeve.vertices), sleeve.faces, 0.0)
    for frame, words in (
        (empty, "no valid depth"),
        (small, "wrong size"),
        (bad_pose, "pose"),
        (old, "older than the estimate"),
    ):
        est = estimator.update(frame, [], {})
        assert not est.ok and words in est.reason
        assert est.stamp == 0.04 and est.n_points == 0
        assert np.array_equal(est.vertices, good.vertices)
        assert np.array_equal(estimator.vertices, good.vertices)
    # the held estimate ages: it is refused once too old, naming the rejection
    with pytest.raises(StaleEstimateError, match="older than the estimate"):
        estimator.observation(now=0.2, max_age=0.06)


def test_pins_hold_gripped_vertices_at_the_grippers_pose(estimator, sleeve, camera):
    K, T = camera
    ids = sleeve.feature("armhole").loop[:6]
    start = estimator.vertices[ids].copy()
    body0 = _pose(t=(0.1, 0.0, 0.05))
    estimator.grip("l_clamp", ids, body0)
    a = np.radians(30.0)
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    body1 = _pose(Rz, (0.12, 0.03, 0.07))
    frame = render(K, T, world(sleeve.vertices), sleeve.faces, 0.04)
    est = estimator.update(frame, [], {"l_clamp": body1})
    expected = (start - body0[:3, 3]) @ Rz.T + body1[:3, 3]
    assert np.allclose(est.vertices[ids], expected, atol=1e-12)
    assert np.all(est.confidence[ids] == 1.0)
    with pytest.raises(UnknownNameError):
        estimator.update(render(K, T, world(sleeve.vertices), sleeve.faces, 0.08), [], {})
    estimator.release("l_clamp")
    assert estimator.gripping == []
    est = estimator.update(render(K, T, world(sleeve.vertices), sleeve.faces, 0.12), [], {})
    assert est.ok


def test_stale_estimates_are_never_silently_used(estimator, sleeve, camera):
    K, T = camera
    estimator.update(render(K, T, world(sleeve.vertices), sleeve.faces, 1.0), [], {})
    obs = estimator.observation(now=1.05, max_age=0.06)
    assert obs.source == "camera" and obs.stamp == 1.0
    assert obs.vertices.shape == (sleeve.n_vertices, 3) and obs.confidence is not None
    assert np.array_equal(obs.faces, sleeve.faces)
    assert estimator.age(1.05) == pytest.approx(0.05)
    with pytest.raises(StaleEstimateError) as info:
        estimator.observation(now=1.07, max_age=0.06)
    assert isinstance(info.value, RobodressError)
    assert info.value.age == pytest.approx(0.07) and "70 ms" in str(info.value)


def test_bad_initial_vertices_are_refused(sleeve):
    with pytest.raises(ConfigError):
        ClothEstimator(sleeve, np.zeros((3, 3)))
    with pytest.raises(ConfigError):
        EstimatorSettings(stride=0)


def _body_pose(backend, body: str) -> np.ndarray:
    bid = backend.scene.body_id(body)
    return _pose(backend.data.xmat[bid].reshape(3, 3), backend.data.xpos[bid])


def test_end_to_end_in_the_twin(sleeve_scene, rig):
    """The held sleeve swings as the clamp moves and the right arm passes in front."""
    errors_seen, errors_all = [], []
    with SimBackend(sleeve_scene) as backend:
        scene = sleeve_scene
        camera = backend.depth_camera(mode="cpu")
        truth = backend.cloth_observation().vertices
        estimator = ClothEstimator(scene.garment, truth, stamp=float(backend.data.time))
        for (effector, _), ids in scene.grip_vertices.items():
            body = rig.effector(effector).body
            estimator.grip(effector, ids, _body_pose(backend, body), truth[ids])
        q = backend.read_state().q.copy()
        moves = {"l_shoulder_pitch": 0.004, "r_shoulder_pitch": 0.02, "r_elbow": 0.02}
        for tick in range(40):
            for joint, step in moves.items():
                q[rig.joint_index(joint)] += step
            backend.send_positions(q)
            backend.wait_for_tick()
            if tick % 2:
                continue
            frame = camera.read()
            occluders = [(p0, p1, r) for _, p0, p1, r in backend.capsules_world()]
            poses = {e: _body_pose(backend, rig.effector(e).body) for e in estimator.gripping}
            est = estimator.update(frame, occluders, poses)
            assert est.ok, est.reason
            truth = backend.cloth_observation().vertices
            err = np.linalg.norm(est.vertices - truth, axis=1)
            seen = visible_vertices(truth, frame.K, frame.T_world_camera, frame.depth_m(), 0.01)
            errors_seen.append(err[seen].mean())
            errors_all.append(err.mean())
        moved = np.linalg.norm(truth - scene.vertices(scene.make_data()), axis=1).mean()
        obs = estimator.observation(float(backend.data.time), 2 * backend.control_dt)
    assert obs.source == "camera"
    assert moved > 0.03  # the cloth did move (6 cm on average)
    # measured 0.9 cm on the seen vertices and 1.0 cm over all (300 vertices)
    assert np.mean(errors_seen) < 0.014
    assert np.mean(errors_all) < 0.015


def test_a_strided_frame_gives_fewer_points_and_a_similar_fit(sleeve, camera):
    K, T = camera
    target = world(bend(sleeve.vertices, 0.2))
    frame = render(K, T, target, sleeve.faces, stamp=0.04)
    full = ClothEstimator(sleeve, world(sleeve.vertices)).update(frame, [], {})
    half = ClothEstimator(sleeve, world(sleeve.vertices), EstimatorSettings(stride=2))
    est = half.update(frame, [], {})
    assert est.ok and 0.15 * full.n_points < est.n_points < 0.4 * full.n_points
    err_full = np.linalg.norm(full.vertices - target, axis=1).mean()
    err_half = np.linalg.norm(est.vertices - target, axis=1).mean()
    assert err_half < 1.5 * err_full + 0.002


def test_the_warm_start_follows_a_moving_grip(sleeve, camera):
    """A sleeve slid along its own axis looks the same to depth; with ``grip_follow`` the
    estimate slides with the grip that moves it, without it the estimate stays behind."""
    K, T = camera
    ids = sleeve.feature("armhole").loop
    rest = world(sleeve.vertices)
    errors = {}
    for follow in (0.0, 1.0):
        est = ClothEstimator(sleeve, rest, EstimatorSettings(grip_follow=follow), stamp=0.0)
        est.grip("l_clamp", ids, _pose())
        for k in (1, 2, 3):  # 1 cm per frame toward the cuff
            truth = world(sleeve.vertices - np.array([0.0, 0.0, 0.01 * k]))
            body = _pose(t=truth[0] - rest[0])
            out = est.update(render(K, T, truth, sleeve.faces, 0.04 * k), [], {"l_clamp": body})
            assert out.ok
        far = np.argsort(sleeve.vertices[:, 2])[:50]  # the cuff end, 45 cm from the grip
        errors[follow] = np.linalg.norm(out.vertices[far] - truth[far], axis=1).mean()
    assert errors[1.0] < 0.6 * errors[0.0], errors


def test_a_bad_motion_is_refused(estimator, sleeve, camera):
    K, T = camera
    frame = render(K, T, world(sleeve.vertices), sleeve.faces, stamp=0.04)
    with pytest.raises(ValueError, match="motion must be finite"):
        estimator.update(frame, [], {}, np.zeros((3, sleeve.n_vertices)))
    bad = np.zeros((sleeve.n_vertices, 3))
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="motion must be finite"):
        estimator.update(frame, [], {}, bad)
