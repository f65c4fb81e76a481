"""The physics prior: meshes carried between resolutions, kinematic pins, motion, correction."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.cloth import make_sleeve
from robodress.perception.cloth_prior import ClothPrior, surface_weights
from robodress.perception.estimator import ClothEstimator

from .conftest import render, world


def _pose(t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def test_surface_weights_carry_a_mesh_onto_itself_and_across_resolutions(sleeve):
    W = surface_weights(sleeve.vertices, sleeve.faces, sleeve.vertices)
    assert np.allclose(W @ sleeve.vertices, sleeve.vertices, atol=1e-9)
    assert np.allclose(np.asarray(W.sum(axis=1)).reshape(-1), 1.0)
    coarse = make_sleeve(0.06, 0.45, n_vertices=200)
    W = surface_weights(coarse.vertices, coarse.faces, sleeve.vertices)
    gap = np.linalg.norm(W @ coarse.vertices - sleeve.vertices, axis=1)
    assert gap.max() < 0.004  # the chord of a coarse ring, not a nearest-vertex jump
    assert W.getnnz(axis=1).max() == 3


@pytest.fixture()
def prior(sleeve_scene, sleeve):
    """A prior on the twin's 300-vertex sleeve scene; the 500-vertex sleeve is the template."""
    data = sleeve_scene.make_data()
    coarse_world = sleeve_scene.vertices(data)
    to_template = surface_weights(
        sleeve_scene.garment.vertices, sleeve_scene.garment.faces, sleeve.vertices
    )
    q = data.qpos[: sleeve_scene.rig.nq].copy()
    start = to_template @ coarse_world
    return ClothPrior(sleeve_scene, sleeve.vertices, sleeve.faces, start, q, 0.0)


def _grip(prior: ClothPrior, sleeve_scene, sleeve, pose: np.ndarray) -> np.ndarray:
    held = sleeve_scene.grips[next(iter(sleeve_scene.grips))].vertices
    rest = sleeve_scene.garment.vertices[held]
    template_ids = np.unique(np.argmin(np.linalg.norm(sleeve.vertices[:, None] - rest, axis=2), 0))
    prior.grip("l_clamp", template_ids, pose)
    return prior._pins["l_clamp"].vertex_ids


def test_pinned_cloth_hangs_still_and_follows_a_moving_gripper(prior, sleeve_scene, sleeve):
    start = prior.vertices()
    q = prior.data.qpos[: prior.nq].copy()
    pins = _grip(prior, sleeve_scene, sleeve, _pose())
    assert len(pins) >= 3
    prior.advance(0.5, q, {"l_clamp": _pose()})
    # Held still, it stays about where it hung: the briefly settled scene on its own
    # grip equalities moves 7 mm in this time; light pins, or masses changed without
    # recomputing MuJoCo's constants, let it fall 11 cm or fly off.
    assert np.linalg.norm(prior.vertices() - start, axis=1).mean() < 0.02
    assert np.allclose(prior.vertices()[pins], start[pins], atol=2e-4)
    before = prior.vertices()
    shift = np.array([0.03, 0.0, 0.0])
    prior.advance(0.8, q, {"l_clamp": _pose(shift)})
    moved = prior.vertices() - before
    assert np.allclose(moved[pins], shift, atol=1e-4)  # on the gripper at the stamp
    assert moved[:, 0].mean() > 0.01  # the cloth came along
    with pytest.raises(Exception, match="l_clamp"):
        prior.advance(1.0, q, {})


def test_motion_is_the_template_s_since_the_last_correction(prior, sleeve_scene, sleeve):
    q = prior.data.qpos[: prior.nq].copy()
    _grip(prior, sleeve_scene, sleeve, _pose())
    assert np.allclose(prior.motion(), 0.0)
    prior.advance(0.3, q, {"l_clamp": _pose((0.0, 0.02, 0.0))})
    motion = prior.motion()
    assert motion.shape == (sleeve.n_vertices, 3)
    assert motion[:, 1].mean() > 0.005
    fitted = prior.to_template @ prior.vertices() + np.array([0.0, 0.0, 0.01])
    free = np.ones(len(prior.vertices()), bool)
    free[prior._pins["l_clamp"].vertex_ids] = False
    before = prior.vertices()
    prior.correct(fitted, gain=0.0)
    assert np.allclose(prior.vertices(), before) and np.allclose(prior.motion(), 0.0)
    prior.correct(fitted, gain=1.0)
    target = prior.from_template @ fitted
    assert np.allclose(prior.vertices()[free], target[free], atol=1e-9)
    assert np.allclose(prior.vertices()[~free], before[~free])  # pins stay on the gripper
    assert np.allclose(prior.data.qvel[prior._dofs[free]], 0.0)


def test_the_estimator_starts_its_fit_from_the_given_motion(sleeve, camera):
    """A slide along the sleeve's own axis is invisible to depth: given as the motion,
    the estimate slides; without it, the cuff end stays behind."""
    K, T = camera
    rest = world(sleeve.vertices)
    far = np.argsort(sleeve.vertices[:, 2])[:50]
    errors = {}
    for given in (False, True):
        est = ClothEstimator(sleeve, rest, stamp=0.0)
        last = rest
        for k in (1, 2, 3):  # 1 cm per frame toward the cuff
            truth = world(sleeve.vertices - np.array([0.0, 0.0, 0.01 * k]))
            motion = truth - last if given else None
            out = est.update(render(K, T, truth, sleeve.faces, 0.04 * k), [], {}, motion)
            assert out.ok
            last = truth
        errors[given] = np.linalg.norm(out.vertices[far] - truth[far], axis=1).mean()
    assert errors[True] < 0.5 * errors[False], errors


def test_bad_inputs_are_refused_with_what_was_wrong(prior, sleeve):
    with pytest.raises(ValueError, match="joint positions must be"):
        prior.advance(0.1, np.zeros(3), {})
    with pytest.raises(ValueError, match="finite"):
        prior.advance(0.1, np.full(prior.nq, np.nan), {})
    with pytest.raises(ValueError, match="gain"):
        prior.correct(sleeve.vertices, gain=2.0)
    with pytest.raises(ValueError, match="template positions"):
        prior.correct(sleeve.vertices[:10])


def test_a_prior_of_another_garment_is_refused(sleeve_scene):
    from robodress.errors import ConfigError

    wide = make_sleeve(0.09, 0.45, n_vertices=500)  # not the scene's 6 cm sleeve
    q = np.zeros(sleeve_scene.rig.nq)
    with pytest.raises(ConfigError, match="does not match the template"):
        ClothPrior(sleeve_scene, wide.vertices, wide.faces, wide.vertices, q, 0.0)


def test_a_long_gap_is_caught_up_on_its_end_only(prior):
    from robodress.perception.cloth_prior import MAX_SPAN

    q = prior.data.qpos[: prior.nq].copy()
    before = prior.data.time
    prior.advance(30.0, q, {})
    assert prior.stamp == pytest.approx(30.0, abs=prior.dt)
    assert prior.data.time - before == pytest.approx(MAX_SPAN, abs=prior.dt)
