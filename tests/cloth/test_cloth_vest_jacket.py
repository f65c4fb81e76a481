import numpy as np
import pytest

from robodress.cloth import Garment, TwoLayerMesh, feature_distance, make_jacket, make_vest
from robodress.cloth.mesh_ops import boundary_loops, face_normals
from robodress.errors import ConfigError


def outward_fraction(g):
    # normals point away from the body's vertical axis or the sleeve's axis: test on the body
    fn = face_normals(g.vertices, g.faces)
    c = g.vertices[g.faces].mean(axis=1)
    body = np.abs(c[:, 0]) < 0.12
    radial = c[body].copy()
    radial[:, 2] = 0.0
    return np.mean(np.einsum("ij,ij->i", fn[body], radial) > 0)


@pytest.mark.parametrize("n", [300, 1000, 3000])
def test_vest(n):
    g = make_vest(n_vertices=n)
    assert 0.8 * n <= g.n_vertices <= 1.25 * n
    assert set(g.features) == {
        "hem",
        "collar",
        "left_armhole",
        "right_armhole",
        "left_armhole_target",
        "right_armhole_target",
    }
    assert len(boundary_loops(g.faces, g.n_vertices)) == 4
    assert g.features["left_armhole_target"].opening == "left_armhole"
    assert outward_fraction(g) == 1.0
    left = g.vertices[g.features["left_armhole"].loop].mean(axis=0)
    assert left[0] > 0.12 and g.vertices[g.features["right_armhole"].loop].mean(axis=0)[0] < -0.12
    arm = g.vertices[g.features["left_armhole"].loop]
    target = g.vertices[g.features["left_armhole_target"].loop]
    assert np.linalg.norm(target - left, axis=1).min() > np.linalg.norm(arm - left, axis=1).max()


@pytest.mark.parametrize("n", [600, 3000])
def test_jacket(n, tmp_path):
    g = make_jacket(n_vertices=n)
    assert 0.85 * n <= g.n_vertices <= 1.15 * n
    kinds = {k: f.kind for k, f in g.features.items()}
    assert kinds == {
        "collar": "boundary",
        "hem": "boundary",
        "left_cuff": "boundary",
        "right_cuff": "boundary",
        "left_armhole": "interior",
        "right_armhole": "interior",
        "left_armhole_target": "interior",
        "right_armhole_target": "interior",
    }
    assert len(boundary_loops(g.faces, g.n_vertices)) == 4
    assert outward_fraction(g) == 1.0
    cuff = g.vertices[g.features["left_cuff"].loop].mean(axis=0)
    assert cuff[0] > 0.4 and cuff[2] < 0.3  # out to the left and down
    g.to_files(tmp_path / "j.obj", tmp_path / "j.json")
    assert Garment.load(tmp_path / "j.obj", tmp_path / "j.json").features == g.features


def test_jacket_geodesic_inside_the_sleeve_is_cut():
    g = make_jacket(n_vertices=1500)
    tl = TwoLayerMesh.from_garment(g)
    d = feature_distance(g, tl, "left_armhole_target", "inner")
    n = g.n_vertices
    inner = d[n:]
    seam = g.features["left_armhole"].loop
    cuff = g.features["left_cuff"].loop
    other_cuff = g.features["right_cuff"].loop
    assert inner[seam].max() < 0.15  # the seam is 5-12 cm from the ring, on the near side
    assert inner[cuff].min() > inner[other_cuff].max()  # the far side is reached around


def test_bad_sizes():
    with pytest.raises(ConfigError, match="neck_radius"):
        make_vest(neck_radius=0.2)
    with pytest.raises(ConfigError, match="interior_depth"):
        make_jacket(interior_depth=0.6)
    with pytest.raises(ConfigError, match="armhole_radius"):
        make_vest(armhole_radius=0.3)
