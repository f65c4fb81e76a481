"""Cloth segmentation: capsule and sphere removal, workspace crop, push-out of limbs."""

from __future__ import annotations

import numpy as np

from robodress.perception.segmentation import (
    capsule_clearance,
    push_out_of_capsules,
    segment_cloth,
)

CAPSULES = [
    (np.array([0.0, 0.0, -0.1]), np.array([0.0, 0.0, 0.1]), 0.05),
    (np.array([0.2, 0.0, 0.0]), np.array([0.3, 0.1, 0.0]), 0.03),
    (np.array([-0.2, 0.1, 0.0]), np.array([-0.2, 0.1, 0.0]), 0.04),  # a sphere
]


def _brute_clearance(points, capsules):
    out = np.full(len(points), np.inf)
    for a, b, r in capsules:
        ba = b - a
        t = np.clip((points - a) @ ba / max(ba @ ba, 1e-16), 0, 1)
        d = np.linalg.norm(points - (a + t[:, None] * ba), axis=1) - r
        out = np.minimum(out, d)
    return out


def test_points_inside_capsules_and_spheres_are_removed():
    inside = np.array([[0.0, 0.0, 0.0], [0.0, 0.04, 0.12], [0.25, 0.05, 0.0], [-0.2, 0.13, 0]])
    outside = np.array([[0.0, 0.07, 0.0], [0.25, 0.05, 0.05], [-0.2, 0.16, 0.0], [0.5, 0.5, 0]])
    keep = segment_cloth(np.r_[inside, outside], CAPSULES, None, 0.0)
    assert keep.tolist() == [False] * 4 + [True] * 4


def test_margin_grows_the_capsules():
    p = np.array([[0.0, 0.055, 0.0], [0.0, 0.065, 0.0]])  # 5 and 15 mm from the surface
    assert segment_cloth(p, CAPSULES, None, 0.0).tolist() == [True, True]
    assert segment_cloth(p, CAPSULES, None, 0.01).tolist() == [False, True]


def test_workspace_crops_the_cloud():
    p = np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 1.5], [-0.1, 0.5, 0.5]])
    box = (np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0]))
    assert segment_cloth(p, [], box, 0.0).tolist() == [True, False, False]


def test_agrees_with_a_brute_force_test_in_any_point_order():
    rng = np.random.default_rng(1)
    # image-like order: rows of neighbouring points, plus a shuffled copy
    u, v = np.meshgrid(np.linspace(-0.35, 0.35, 140), np.linspace(-0.2, 0.2, 80))
    rows = np.stack([u.ravel(), v.ravel(), 0.03 * np.sin(20 * u.ravel())], axis=1)
    for pts in (rows, rng.permutation(rows)):
        keep = segment_cloth(pts, CAPSULES, None, 0.01)
        expected = _brute_clearance(pts, CAPSULES) >= 0.01
        assert np.array_equal(keep, expected)
        assert 0.05 < 1 - keep.mean() < 0.5  # some are removed, most kept
    assert np.allclose(capsule_clearance(rows, CAPSULES), _brute_clearance(rows, CAPSULES))


def test_no_capsules_keeps_everything():
    pts = np.random.default_rng(2).normal(size=(100, 3))
    assert segment_cloth(pts, [], None, 0.01).all()
    assert np.isinf(capsule_clearance(pts, [])).all()


def test_push_out_leaves_points_outside_and_moves_only_those_inside():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.3, 0.3, (6000, 3))
    out = push_out_of_capsules(pts, CAPSULES, 0.003)
    assert capsule_clearance(out, CAPSULES).min() > 0.003 - 1e-9
    outside = _brute_clearance(pts, CAPSULES) >= 0.003
    assert np.array_equal(out[outside], pts[outside])
    assert (~outside).sum() > 50


def test_push_out_is_perpendicular_to_the_axis():
    # inside the first capsule's cylinder and over its top cap: z is kept
    pts = np.array([[0.01, 0.02, 0.05], [0.0, 0.01, 0.12]])
    out = push_out_of_capsules(pts, CAPSULES[:1], 0.0)
    assert np.allclose(out[:, 2], pts[:, 2])
    assert np.allclose(capsule_clearance(out, CAPSULES[:1]), 0.0, atol=1e-9)
    # the direction away from the axis is kept
    assert np.allclose(
        out[0, :2] / np.linalg.norm(out[0, :2]), pts[0, :2] / np.linalg.norm(pts[0, :2])
    )


def test_a_margin_per_point_grows_with_the_points_own_value():
    p = np.array([[0.0, 0.065, 0.0], [0.0, 0.065, 0.0]])  # both 15 mm from the surface
    keep = segment_cloth(p, CAPSULES, None, np.array([0.01, 0.02]))
    assert keep.tolist() == [True, False]
    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.35, 0.35, (4000, 3))
    margins = rng.uniform(0.0, 0.03, 4000)
    keep = segment_cloth(pts, CAPSULES, None, margins)
    assert np.array_equal(keep, _brute_clearance(pts, CAPSULES) >= margins)
