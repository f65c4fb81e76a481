"""The OAK-like depth noise: depth-dependent spread, holes at edges and grazing angles."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robodress.errors import ConfigError
from robodress.hal.sim.camera import SimDepthCamera
from robodress.perception.camera import CameraSource, DepthFrame, intrinsics_from_fovy
from robodress.perception.noise import NoisyCamera, OakNoise

W, H = 160, 120
K = intrinsics_from_fovy(W, H, 60.0)


def frame(depth: np.ndarray) -> DepthFrame:
    return DepthFrame(depth, K, np.eye(4), 1.5, "cam")


def rays() -> tuple[np.ndarray, np.ndarray]:
    x = (np.arange(W) - K[0, 2]) / K[0, 0]
    y = (np.arange(H) - K[1, 2]) / K[1, 1]
    return np.meshgrid(x, y)


def tilted_plane(alpha_deg: float, distance: float) -> tuple[np.ndarray, np.ndarray]:
    """Depth of a plane turned by alpha about the image's vertical axis, and each ray's angle."""
    x, y = rays()
    a = np.radians(alpha_deg)
    n_dot_r = x * np.sin(a) + np.cos(a)
    z = np.where(n_dot_r > 1e-6, distance / np.maximum(n_dot_r, 1e-6), 0.0)
    angle = np.degrees(np.arccos(np.clip(n_dot_r / np.sqrt(x**2 + y**2 + 1), -1, 1)))
    return z, angle


def test_spread_grows_with_depth_as_modelled():
    noise = OakNoise(dropout=0.0)
    rng = np.random.default_rng(1)
    stds = []
    for z0 in (0.6, 1.2):
        out = noise.apply(frame(np.full((H, W), z0)), rng).depth
        good = out > 0
        assert good.mean() > 0.99  # a fronto-parallel plane has no edges nor grazing pixels
        stds.append(out[good].std())
        expected = float(noise.depth_sigma(z0, K[0, 0]))
        assert stds[-1] == pytest.approx(expected, rel=0.08)
        assert abs(out[good].mean() - z0) < 0.1 * expected + 1e-4
    assert stds[1] / stds[0] == pytest.approx(4.0, rel=0.1)


def test_sigma_matches_an_oak_d():
    # 7.5 cm, 0.1 px, f = 400 px: about 5.3 mm at 1 m
    assert float(OakNoise().depth_sigma(1.0, 400.0)) == pytest.approx(0.00333, rel=0.01)


def test_holes_at_a_depth_edge_only():
    z = np.full((H, W), 0.8)
    z[:, W // 2 :] = 1.4  # a step between columns 79 and 80
    out = OakNoise(dropout=0.0, edge_width_px=2).apply(frame(z), np.random.default_rng(2)).depth
    assert np.all(out[:, W // 2 - 2 : W // 2 + 2] == 0)
    away = np.r_[0 : W // 2 - 3, W // 2 + 3 : W]
    assert np.all(out[1:-1, away] > 0)


def test_small_steps_are_not_edges():
    z = np.full((H, W), 0.8)
    z[:, W // 2 :] = 0.81
    out = OakNoise(dropout=0.0).apply(frame(z), np.random.default_rng(3)).depth
    assert np.all(out > 0)


def test_holes_at_grazing_angles():
    z, angle = tilted_plane(50.0, 1.0)
    noise = OakNoise(subpixel_sigma_px=0.0, dropout=0.0, grazing_deg=78.0)
    out = noise.apply(frame(z), np.random.default_rng(4)).depth
    inner = np.zeros_like(z, dtype=bool)
    inner[1:-1, 1:-1] = z[1:-1, 1:-1] > 0
    steep, shallow = inner & (angle > 79.0), inner & (angle < 77.0)
    assert steep.sum() > 100 and shallow.sum() > 1000
    assert np.all(out[steep] == 0)
    assert np.all(out[shallow] > 0)
    # facing the camera squarely, nothing is dropped
    z0, _ = tilted_plane(0.0, 1.0)
    assert np.all(noise.apply(frame(z0), np.random.default_rng(4)).depth > 0)


def test_zero_stays_zero_and_dtypes_are_kept():
    rng = np.random.default_rng(5)
    z = rng.uniform(0.5, 0.52, (H, W))
    z[rng.random((H, W)) < 0.1] = 0.0
    noise = OakNoise()
    for depth in (z.astype(np.float32), z, np.round(z * 1000).astype(np.uint16)):
        src = frame(depth)
        out = noise.apply(src, rng)
        assert out.depth.dtype == depth.dtype and out.depth.shape == depth.shape
        assert np.all(out.depth[depth == 0] == 0)
        assert np.array_equal(out.K, src.K) and out.stamp == src.stamp
        assert out.frame_id == "cam"
        moved = out.depth_m()[(depth > 0) & (out.depth > 0)] - src.depth_m()[(depth > 0)
                                                                            & (out.depth > 0)]
        assert 0 < np.abs(moved).max() < 0.02


def test_range_limits_and_dropout():
    rng = np.random.default_rng(6)
    z = np.full((H, W), 1.0)
    assert np.all(OakNoise(max_depth_m=0.9).apply(frame(z), rng).depth == 0)
    assert np.all(OakNoise(min_depth_m=1.1).apply(frame(z), rng).depth == 0)
    holes = (OakNoise(dropout=0.05).apply(frame(z), rng).depth == 0).mean()
    assert holes == pytest.approx(0.05, abs=0.01)


def test_bad_parameters_are_refused():
    with pytest.raises(ConfigError, match="baseline_m"):
        OakNoise(baseline_m=0.0)
    with pytest.raises(ConfigError, match="max_depth_m"):
        OakNoise(min_depth_m=2.0, max_depth_m=1.0)


CAPSULE_SCENE = """
<mujoco>
  <worldbody>
    <camera name="cam" pos="0 0 0" xyaxes="1 0 0 0 1 0" fovy="60"/>
    <geom type="capsule" group="1" fromto="-0.3 0 -0.8 0.3 0 -0.8" size="0.08"/>
    <geom type="sphere" group="1" pos="0 0 -7" size="5.5"/>
  </worldbody>
</mujoco>
"""


def test_noisy_camera_wraps_the_twin_camera():
    model = mujoco.MjModel.from_xml_string(CAPSULE_SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    clean = SimDepthCamera(model, data, "cam", W, H, mode="cpu", uint16=True)
    cam = NoisyCamera(clean, OakNoise(), np.random.default_rng(7))
    assert isinstance(cam, CameraSource) and cam.frame_id == "cam"
    a, b = clean.read(), cam.read()
    assert b.depth.dtype == np.uint16 and np.array_equal(a.T_world_camera, b.T_world_camera)
    capsule = (a.depth > 0) & (a.depth < 1000)
    assert 500 < capsule.sum() < 0.5 * capsule.size
    assert np.all(a.depth > 0)  # the background sphere fills the rest
    # the capsule's silhouette loses depth on both sides; its face keeps most of it
    rim = capsule & ~np.roll(capsule, 1, axis=0)
    assert np.all(b.depth[rim] == 0) and np.all(b.depth[np.roll(rim, -1, axis=0)] == 0)
    assert (b.depth[capsule] > 0).mean() > 0.7
    both = capsule & (b.depth > 0)  # noise of about 7 mm at 0.72 m here
    assert np.abs(b.depth_m()[both] - a.depth_m()[both]).max() < 0.04
    cam.close()
