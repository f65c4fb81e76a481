"""Template registration: a known smooth deformation of the sleeve is recovered."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.errors import ConfigError
from robodress.perception.pointcloud import frame_points
from robodress.perception.registration import (
    RegistrationSettings,
    TemplateRegistration,
    node_basis,
)
from robodress.perception.segmentation import capsule_clearance
from robodress.perception.visibility import CameraView, visible_vertices

from .conftest import bend, render, surface_samples, world

CURVATURES = np.linspace(0.1, 1.0, 10)  # [1/m]: the cuff ends about 9 cm from the start


@pytest.fixture(scope="module")
def registration(sleeve):
    return TemplateRegistration(sleeve.vertices, sleeve.faces)


def _track(registration, sleeve, camera, partial: bool):
    """Follow the sleeve through a bend that grows frame by frame; return the errors."""
    K, T = camera
    rng = np.random.default_rng(0)
    loop = sleeve.feature("armhole").loop
    X = world(sleeve.vertices)
    for c in CURVATURES:
        target = world(bend(sleeve.vertices, c))
        frame = render(K, T, target, sleeve.faces)
        if partial:
            cloud = frame_points(frame)
            view = CameraView(K, T, frame.depth_m())
        else:
            cloud, view = surface_samples(target, sleeve.faces, 3000, rng), None
        result = registration.fit(X, cloud, view, (loop, target[loop]))
        X = result.vertices
    seen = visible_vertices(target, K, T, frame.depth_m(), 0.01)
    moved = np.linalg.norm(world(sleeve.vertices) - target, axis=1)
    return np.linalg.norm(X - target, axis=1), seen, moved, result


def test_a_bend_is_recovered_from_points_all_over_the_sleeve(registration, sleeve, camera):
    err, _, moved, result = _track(registration, sleeve, camera, partial=False)
    assert moved.mean() > 0.03 and moved.max() > 0.08
    assert err.mean() < 0.012
    assert err.mean() < 0.3 * moved.mean()
    assert result.residual < 0.008  # the median cloud point lies on the mesh


def test_a_bend_is_recovered_from_the_camera_facing_half(registration, sleeve, camera):
    err, seen, moved, result = _track(registration, sleeve, camera, partial=True)
    assert 0.3 < seen.mean() < 0.7  # the camera sees about half of the tube
    assert err[seen].mean() < 0.008
    assert err.mean() < 0.012  # the hidden half follows the seen one
    assert err[~seen].mean() < 0.3 * moved[~seen].mean()
    # observed vertices are the seen ones, with full confidence; the rest lower
    assert (result.observed & seen).sum() > 0.7 * result.observed.sum()
    assert np.all(result.confidence[result.observed] == 1.0)
    assert result.confidence[~seen].mean() < 0.6


def test_pins_hold_exactly_and_limbs_push_the_cloth_out(registration, sleeve):
    X = world(sleeve.vertices)
    loop = sleeve.feature("armhole").loop
    pins = X[loop] + np.array([0.0, 0.02, 0.01])
    top, bottom = X[loop].mean(axis=0), X[sleeve.feature("cuff").loop].mean(axis=0)
    along = (bottom - top) / np.linalg.norm(bottom - top)
    side = np.cross(along, [0.0, 1.0, 0.0])
    # an arm in the lower sleeve, off its axis: it pokes 1 cm through one side
    arm = [(top + 0.15 * along + 0.03 * side, bottom + 0.03 * side, 0.04)]
    assert capsule_clearance(X, arm).min() < -0.005
    free = np.setdiff1d(np.arange(len(X)), loop)
    # soft (the default): the limb pulls the cloth toward its surface inside the solve,
    # strongly enough (w_limb 6) that the cloth is out of it after a few frames
    depth = [np.minimum(capsule_clearance(X[free], arm), 0.0).mean()]
    for _ in range(10):  # ten frames
        result = registration.fit(X, np.zeros((0, 3)), None, (loop, pins), arm)
        X = result.vertices
        depth.append(np.minimum(capsule_clearance(X[free], arm), 0.0).mean())
    assert np.array_equal(result.vertices[loop], pins)
    assert np.all(result.confidence[loop] == 1.0)
    assert np.all(np.diff(depth) >= 0)  # the penetration never grows
    assert depth[1] > 0.1 * depth[0]  # most of it goes in the first frame
    assert depth[-1] == 0.0  # and all of it within ten
    # hard: every free vertex ends outside, pins still exact
    hard = TemplateRegistration(sleeve.vertices, sleeve.faces, RegistrationSettings(w_limb=None))
    X = world(sleeve.vertices)
    result = hard.fit(X, np.zeros((0, 3)), None, (loop, pins), arm)
    assert np.array_equal(result.vertices[loop], pins)
    assert capsule_clearance(result.vertices[free], arm).min() >= 0.003 - 1e-9


def test_without_data_the_estimate_stays_put(registration, sleeve):
    X = world(bend(sleeve.vertices, 0.5))
    result = registration.fit(X, np.zeros((0, 3)))
    assert np.abs(result.vertices - X).max() < 0.01
    assert not result.observed.any()


def test_nodes_cover_the_template(sleeve):
    from robodress.perception.registration import _edge_graph

    nodes, B, node_graph = node_basis(_edge_graph(sleeve.vertices, sleeve.edges), 0.06)
    assert 10 < len(nodes) < 60
    assert np.allclose(np.asarray(B.sum(axis=1)).ravel(), 1.0)
    assert (np.asarray((B > 0).sum(axis=1)).ravel() >= 1).all()
    assert np.allclose(node_graph.sum(axis=1), 0.0)


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError):
        RegistrationSettings(w_prior=0.0)
    with pytest.raises(ConfigError):
        RegistrationSettings(iterations=0, coarse_iterations=0)
    with pytest.raises(ConfigError):
        RegistrationSettings(tangential=1.5)
