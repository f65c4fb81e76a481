"""Garment dots: layout, detection in a colour image, matching, and the slide they pin."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from robodress.errors import ConfigError
from robodress.hal.sim import SimBackend
from robodress.perception.camera import DepthFrame, scaled_intrinsics
from robodress.perception.markers import (
    PALETTE,
    MarkerDetections,
    detect_markers,
    marker_layout,
    match_markers,
    neighbour_shift,
    spread_colours,
)
from robodress.perception.pointcloud import frame_points
from robodress.perception.registration import TemplateRegistration
from robodress.perception.visibility import CameraView, to_pixels, visible_vertices

from .conftest import HEIGHT, WIDTH, render, world


def test_the_layout_covers_the_garment_and_keeps_colours_apart(sleeve):
    layout = marker_layout(sleeve.vertices, 0.05, 0.015, 6)
    d = cdist(sleeve.vertices, sleeve.vertices[layout.vertex_ids]).min(axis=1)
    assert d.max() <= 0.05  # every vertex is near a dot
    assert len(np.unique(layout.vertex_ids)) == layout.n_markers > 10
    D = cdist(sleeve.vertices[layout.vertex_ids], sleeve.vertices[layout.vertex_ids])
    same = (layout.colours[:, None] == layout.colours[None]) & ~np.eye(layout.n_markers, dtype=bool)
    assert D[same].min() == pytest.approx(layout.separation)
    assert layout.separation > 1.5 * 0.05  # six colours: same colours well beyond the spacing
    assert set(layout.colours) == set(range(6))


def _smallest_same_colour(D: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """The 8 smallest distances between dots of one colour, smallest first."""
    same = np.triu(colours[:, None] == colours[None], 1)
    return np.sort(D[same])[:8]


def test_spreading_the_colours_never_brings_one_colour_closer(sleeve):
    rng = np.random.default_rng(3)
    for trial in range(20):
        points = rng.uniform(-0.2, 0.2, size=(int(rng.integers(8, 60)), 3))
        D = cdist(points, points)
        k = int(rng.integers(2, 7))
        start = rng.integers(k, size=len(points))
        spread = spread_colours(D, start, k)
        before, after = _smallest_same_colour(D, start), _smallest_same_colour(D, spread)
        assert tuple(after) >= tuple(before), trial  # the change only ever raises them
        assert set(spread) <= set(range(k)) and len(spread) == len(points)
    # The sleeve's layout: spread against the greedy colouring it starts from.
    layout = marker_layout(sleeve.vertices, 0.04, 0.015, 6)
    D = cdist(sleeve.vertices[layout.vertex_ids], sleeve.vertices[layout.vertex_ids])
    same = (layout.colours[:, None] == layout.colours[None]) & ~np.eye(layout.n_markers, dtype=bool)
    assert layout.separation == pytest.approx(D[same].min())
    assert layout.separation > 2.3 * 0.04


@pytest.mark.parametrize(
    ("spacing", "radius", "colours", "field"),
    [
        (0.0, 0.01, 6, "spacing"),
        (0.05, 0.03, 6, "radius"),
        (0.05, 0.01, 7, "colours"),
    ],
)
def test_a_bad_layout_names_its_field(sleeve, spacing, radius, colours, field):
    with pytest.raises(ConfigError, match=field):
        marker_layout(sleeve.vertices, spacing, radius, colours)


def _painted(scale: int = 1):
    """A flat wall 0.8 m ahead with three dots (two of one colour) and a hole under one."""
    K = scaled_intrinsics(np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]]), 1)
    T = np.eye(4)
    depth = np.full((HEIGHT, WIDTH), 0.8)
    image = np.full((scale * HEIGHT, scale * WIDTH, 3), 200, np.uint8)
    dots = {(40.0, 30.0): 0, (120.0, 90.0): 0, (100.0, 40.0): 2, (20.0, 100.0): 1}
    Ks = scaled_intrinsics(K, scale)
    vv, uu = np.mgrid[0 : scale * HEIGHT, 0 : scale * WIDTH]
    for (u, v), c in dots.items():
        us, vs = (u + 0.5) * scale - 0.5, (v + 0.5) * scale - 0.5
        image[(uu - us) ** 2 + (vv - vs) ** 2 <= (2.2 * scale) ** 2] = PALETTE[c]
    depth[98:103, 18:23] = 0.0  # the blue dot lies over a stereo hole
    truth = [
        (c, np.array([(u - K[0, 2]) / K[0, 0] * 0.8, (v - K[1, 2]) / K[1, 1] * 0.8, 0.8]))
        for (u, v), c in dots.items()
    ]
    return image, depth, K, T, Ks, truth


@pytest.mark.parametrize("scale", [1, 2])
def test_dots_are_found_where_they_are_painted(scale):
    image, depth, K, T, _, truth = _painted(scale)
    rng = np.random.default_rng(0)
    noisy = np.clip(image + rng.normal(0, 4, image.shape), 0, 255).astype(np.uint8)
    found = detect_markers(noisy, depth, K, T, PALETTE[:3])
    assert len(found) == 3  # the dot over the hole has no depth: dropped
    assert sorted(found.colours.tolist()) == [0, 0, 2]
    for colour, point in zip(found.colours, found.points, strict=True):
        true_colour, near = min(truth, key=lambda t: np.linalg.norm(t[1] - point))
        assert np.linalg.norm(near - point) < 0.002
        assert colour == true_colour


def test_grey_scenes_and_bad_images():
    depth = np.full((HEIGHT, WIDTH), 0.8)
    grey = np.full((HEIGHT, WIDTH, 3), 128, np.uint8)
    K = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])
    assert len(detect_markers(grey, depth, K, np.eye(4), PALETTE)) == 0
    with pytest.raises(ValueError, match="image must be"):
        detect_markers(grey[:, :100], depth, K, np.eye(4), PALETTE)


def test_a_colour_image_finer_than_the_depth_is_registered_to_it():
    depth = np.ones((HEIGHT, WIDTH), np.float32)
    K = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])
    image = np.zeros((2 * HEIGHT, 2 * WIDTH, 3), np.uint8)
    frame = DepthFrame(depth, K, np.eye(4), 0.0, "c", image)
    assert frame.image_scale == 2
    # pixel centres: depth pixel 0 spans colour pixels 0 and 1, centred at 0.5
    assert frame.image_K()[0, 2] == pytest.approx((79.5 + 0.5) * 2 - 0.5)
    assert frame.image_K()[0, 0] == 200.0
    with pytest.raises(ConfigError, match="image"):
        DepthFrame(depth, K, np.eye(4), 0.0, "c", np.zeros((180, 240, 3), np.uint8))


def _detections(colours, points) -> MarkerDetections:
    points = np.asarray(points, float)
    return MarkerDetections(
        np.asarray(colours), np.zeros((len(points), 2)), points, np.ones(len(points), int)
    )


def test_matching_is_one_to_one_within_the_gate_and_by_colour(sleeve):
    layout = marker_layout(sleeve.vertices, 0.05, 0.015, 6)
    X = sleeve.vertices
    pick = np.flatnonzero(layout.colours == 0)[:3]
    ids = layout.vertex_ids[pick]
    offset = np.array([0.005, 0.0, 0.0])
    found = _detections(
        [0, 0, 0, 0, 1],
        [
            X[ids[2]] + offset,
            X[ids[0]] + offset,
            X[ids[0]] + 2 * offset,  # a second detection at the same dot: one wins
            X[ids[1]] + [0.2, 0.0, 0.0],  # far from every red dot: dropped
            X[ids[1]],  # green, but no green dot is here: dropped
        ],
    )
    got, points = match_markers(found, layout, X, gate=0.03)
    assert sorted(got.tolist()) == sorted([ids[0], ids[2]])
    for v, p in zip(got, points, strict=True):
        assert np.linalg.norm(p - X[v]) < 0.006
    hidden = layout.vertex_ids != ids[0]  # the first dot is behind something
    got, _ = match_markers(found, layout, X, gate=0.03, candidates=hidden)
    assert ids[0] not in got


def test_dots_pin_a_slide_that_depth_cannot_see(sleeve, camera):
    """The sleeve turned about its own axis: the same surface, every vertex moved."""
    K, T = camera
    rest = sleeve.vertices
    centre = rest[:, :2].mean(axis=0)
    a = np.radians(25.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    turned = rest.copy()
    turned[:, :2] = (rest[:, :2] - centre) @ R.T + centre
    start, target = world(rest), world(turned)
    assert np.linalg.norm(target - start, axis=1).mean() > 0.02
    frame = render(K, T, target, sleeve.faces)
    cloud, view = frame_points(frame), CameraView(K, T, frame.depth_m())
    registration = TemplateRegistration(rest, sleeve.faces)
    layout = marker_layout(rest, 0.04, 0.012, 6)
    seen = visible_vertices(target, K, T, frame.depth_m(), 0.01)
    dots = layout.vertex_ids[seen[layout.vertex_ids]]
    assert len(dots) >= 6
    X_depth, X_dots = start.copy(), start.copy()
    for _ in range(8):  # frames of a still scene
        X_depth = registration.fit(X_depth, cloud, view).vertices
        tracks = (dots, target[dots], np.ones(len(dots)))
        X_dots = registration.fit(X_dots, cloud, view, tracks=tracks).vertices
    err_depth = np.linalg.norm(X_depth - target, axis=1)[seen].mean()
    err_dots = np.linalg.norm(X_dots - target, axis=1)[seen].mean()
    assert err_depth > 0.015  # depth alone leaves the turn where it was
    assert err_dots < 0.2 * err_depth  # measured 2.6 mm against 2.6 cm


def test_bad_tracks_are_refused(sleeve):
    registration = TemplateRegistration(sleeve.vertices, sleeve.faces)
    X = sleeve.vertices
    with pytest.raises(ValueError, match="tracks"):
        registration.fit(X, X, tracks=(np.array([len(X)]), X[:1], np.ones(1)))
    with pytest.raises(ValueError, match="finite"):
        registration.fit(X, X, tracks=(np.array([0]), np.full((1, 3), np.nan), np.ones(1)))


def test_the_twin_paints_the_dots_where_the_cloth_is(sleeve_scene):
    layout = marker_layout(sleeve_scene.garment.vertices, 0.04, 0.015, 6)
    with SimBackend(sleeve_scene) as backend:
        frame = backend.depth_camera(mode="cpu", markers=layout).read()
        truth = backend.cloth_observation().vertices
    assert frame.image is not None and frame.image.shape == (*frame.shape, 3)
    found = detect_markers(
        frame.image, frame.depth_m(), frame.K, frame.T_world_camera, layout.palette
    )
    ids, points = match_markers(found, layout, truth, gate=0.4 * layout.separation)
    seen = visible_vertices(truth, frame.K, frame.T_world_camera, frame.depth_m(), 0.01)
    assert len(ids) >= 0.5 * seen[layout.vertex_ids].sum() >= 4
    err = np.linalg.norm(points - truth[ids], axis=1)
    assert np.median(err) < 0.008
    u, v, _ = to_pixels(truth[ids], frame.K, frame.T_world_camera)
    assert np.all((u >= 0) & (u < frame.shape[1]) & (v >= 0) & (v < frame.shape[0]))


def test_a_uint16_camera_keeps_its_colour_image(sleeve_scene):
    layout = marker_layout(sleeve_scene.garment.vertices, 0.05, 0.015, 6)
    with SimBackend(sleeve_scene) as backend:
        frame = backend.depth_camera(mode="cpu", uint16=True, markers=layout, image_scale=2).read()
    assert frame.depth.dtype == np.uint16
    assert frame.image is not None and frame.image_scale == 2
    with pytest.raises(ConfigError, match="cpu"):
        backend.depth_camera(mode="gl", markers=layout)


def test_dots_off_the_template_are_refused(sleeve):
    from robodress.perception.estimator import ClothEstimator

    layout = marker_layout(sleeve.vertices, 0.05, 0.015, 6)
    bad = dataclasses.replace(layout, vertex_ids=layout.vertex_ids + sleeve.n_vertices)
    with pytest.raises(ConfigError, match="markers"):
        ClothEstimator(sleeve, sleeve.vertices, markers=bad)


def test_the_matched_dots_correction_is_carried_to_their_neighbours(sleeve):
    layout = marker_layout(sleeve.vertices, 0.05, 0.015, 6)
    rest = sleeve.vertices[layout.vertex_ids]
    slide = np.array([0.0, 0.0, 0.05])  # the prediction is 5 cm off: beyond the gate
    truth = sleeve.vertices + slide
    found = _detections(layout.colours, truth[layout.vertex_ids])
    gate = 0.4 * layout.separation
    assert gate < 0.05 < layout.separation
    first, points = match_markers(found, layout, sleeve.vertices, gate)
    assert np.sum(np.linalg.norm(points - truth[first], axis=1) < 1e-9) < 0.2 * layout.n_markers
    shift = neighbour_shift(rest[:3], np.tile(slide, (3, 1)), rest)
    assert np.allclose(shift, slide)
    shifted = sleeve.vertices.copy()
    shifted[layout.vertex_ids] += shift
    second, points = match_markers(found, layout, shifted, gate)
    assert len(second) == layout.n_markers
    assert np.allclose(points, truth[second])


def test_blob_medians_match_numpys_per_blob():
    from robodress.perception.markers import _blob_medians

    rng = np.random.default_rng(0)
    for _ in range(100):
        n = int(rng.integers(1, 8))
        blob = rng.integers(0, n, int(rng.integers(1, 40)))
        z = np.where(rng.random(len(blob)) < 0.3, 0.0, rng.random(len(blob)))
        med, has = _blob_medians(blob, z, n)
        for k in range(n):
            zk = z[(blob == k) & (z > 0)]
            assert has[k] == (len(zk) > 0)
            if len(zk):
                assert med[k] == pytest.approx(np.median(zk))
