"""Scene parameters are validated; the placement math puts the arc where it belongs."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.errors import ConfigError
from robodress.hal.sim import SceneParams
from robodress.hal.sim.mannequin import Mannequin
from robodress.hal.sim.placement import (
    garment_rotation,
    pad_plane_frame,
    pad_pose_frame,
    quat_from_matrix,
    rotation_about,
)


def test_params_reject_bad_values_and_unknown_keys():
    with pytest.raises(ConfigError, match="valid: assist, sleeve"):
        SceneParams(scene="trousers")
    with pytest.raises(ConfigError, match="tunnels"):
        SceneParams(timestep=0.008)
    with pytest.raises(ConfigError, match="friction"):
        SceneParams(friction=0.0)
    with pytest.raises(ConfigError, match="scene.colour"):
        SceneParams.from_mapping({"colour": "red"})
    p = SceneParams.from_mapping({"scene": "assist", "n_vertices": 300, "q_start": [0.0] * 13})
    assert p.scene == "assist" and p.q_start == (0.0,) * 13
    assert p.replace(friction=0.2).friction == 0.2


def test_mannequin_overrides_and_landmarks():
    m = Mannequin.from_mapping({"shoulder": [0.4, 0.0, 1.0], "arm_dir": [0, 1, 0]})
    pts = m.points()
    np.testing.assert_allclose(pts["elbow"], [0.4, 0.32, 1.0])
    np.testing.assert_allclose(pts["wrist"], [0.4, 0.60, 1.0])
    assert m.limb_polyline().shape == (4, 3)
    with pytest.raises(ConfigError, match="mannequin.legs"):
        Mannequin.from_mapping({"legs": 2})


def test_garment_rotation_maps_arc_middle_and_normal():
    rng = np.random.default_rng(3)
    for _ in range(20):
        up = rng.normal(size=3)
        up /= np.linalg.norm(up)
        n = rng.normal(size=3)
        n -= up * (n @ up)
        n /= np.linalg.norm(n)
        c = np.array([np.cos(1.0), np.sin(1.0), 0.0])
        R = garment_rotation(c, up, n)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R @ c, up, atol=1e-12)
        np.testing.assert_allclose(R @ [0, 0, 1], n, atol=1e-12)
        q = quat_from_matrix(R)
        w, x, y, z = q
        Rq = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(Rq, R, atol=1e-9)


def test_pad_frames_put_the_opening_across_the_pad():
    u = np.array([0.56, 0.83, 0.0])
    up, n = pad_pose_frame(u, [-1.0, 0.0, 0.0], 0.0)
    assert abs(up @ u) < 1e-12 and abs(n @ u) < 1e-12 and up[2] > 0.99
    assert n[0] < 0  # faces back toward -x
    tip = np.array([0.77, -0.53, -0.36])
    up2, n2 = pad_plane_frame(u, tip)
    assert up2 @ tip < 0 and n2[2] > 0 and abs(up2 @ n2) < 1e-12
    np.testing.assert_allclose(rotation_about(u / np.linalg.norm(u), 0.3) @ u, u, atol=1e-12)


def test_named_start_poses_are_the_scene_layouts(rig):
    from robodress.hal.sim.scenes import layout, named_poses

    poses = named_poses()
    for pose, scene in (("sleeve_start", "sleeve"), ("assist_start", "assist")):
        q = np.array([poses[pose][n] for n in rig.joint_names])
        np.testing.assert_allclose(q, layout(scene).q_start)
        assert np.all(q >= rig.q_min) and np.all(q <= rig.q_max)
