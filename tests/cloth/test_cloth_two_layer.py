import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robodress.cloth import make_sleeve
from robodress.cloth.mesh_ops import boundary_edges, face_normals
from robodress.cloth.two_layer import INNER, OUTER, STRIP, TwoLayerMesh
from robodress.cloth.validation import validate_mesh
from robodress.errors import ConfigError


@pytest.fixture(scope="module")
def sleeve():
    return make_sleeve(n_vertices=500)


def test_two_layer_is_closed_and_consistently_oriented(sleeve):
    tl = TwoLayerMesh.from_garment(sleeve)
    n, m = sleeve.n_vertices, len(sleeve.faces)
    assert tl.rest_positions.shape == (2 * n, 3)
    rim = len(sleeve.features["armhole"].loop) + len(sleeve.features["cuff"].loop)
    assert len(tl.faces) == 2 * m + 2 * rim
    validate_mesh(np.array(tl.rest_positions), np.array(tl.faces), None)  # raises if not
    assert len(boundary_edges(tl.faces, 2 * n)) == 0
    np.testing.assert_array_equal(tl.source, np.r_[np.arange(n), np.arange(n)])
    assert (tl.layer[:n] == OUTER).all() and (tl.layer[n:] == INNER).all()
    assert (tl.face_layer == STRIP).sum() == 2 * rim


def test_inner_layer_faces_the_axis(sleeve):
    tl = TwoLayerMesh.from_garment(sleeve, offset=0.004)
    p = tl.rest_positions
    n = sleeve.n_vertices
    r_src = np.linalg.norm(sleeve.vertices[:, :2], axis=1)
    r_out = np.linalg.norm(p[:n, :2], axis=1)
    r_in = np.linalg.norm(p[n:, :2], axis=1)
    assert (r_in < r_src).all() and (r_out > r_src).all()
    np.testing.assert_allclose(np.linalg.norm(p[:n] - p[n:], axis=1), 0.008, rtol=1e-9)
    ring = sleeve.features["armhole_target"].loop
    np.testing.assert_allclose(r_out[ring], 0.064, atol=2e-4)
    np.testing.assert_allclose(r_in[ring], 0.056, atol=2e-4)
    # inner faces' normals point toward the axis, outer faces' away from it
    fn = face_normals(p, tl.faces)
    centre = p[tl.faces].mean(axis=1)
    radial = np.einsum("ij,ij->i", fn[:, :2], centre[:, :2])
    assert (radial[tl.face_layer == OUTER] > 0).all()
    assert (radial[tl.face_layer == INNER] < 0).all()
    np.testing.assert_array_equal(tl.vertex("inner", ring), ring + n)
    with pytest.raises(ConfigError, match="valid: inner, outer"):
        tl.vertex("middle", ring)


def test_update_follows_rigid_motion_and_deformation(sleeve):
    tl = TwoLayerMesh.from_garment(sleeve)
    rot = Rotation.from_euler("xyz", [0.3, -1.0, 2.0]).as_matrix()
    shift = np.array([0.1, -0.2, 0.5])
    moved = tl.update(sleeve.vertices @ rot.T + shift)
    np.testing.assert_allclose(moved, tl.rest_positions @ rot.T + shift, atol=1e-12)
    squashed = np.array(sleeve.vertices) * [1.0, 0.5, 1.0]
    p = tl.update(squashed)
    n = sleeve.n_vertices
    np.testing.assert_allclose(0.5 * (p[:n] + p[n:]), squashed, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(p[:n] - p[n:], axis=1), 2 * tl.offset)
    with pytest.raises(ConfigError, match="offset"):
        TwoLayerMesh.from_garment(sleeve, offset=0.0)
