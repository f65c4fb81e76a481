import numpy as np
import pytest
from scipy.spatial import Delaunay

from robodress.cloth import make_sleeve
from robodress.cloth.geodesic import feature_distance, mesh_distance, one_sided_distance
from robodress.cloth.mesh_ops import boundary_loops
from robodress.cloth.two_layer import TwoLayerMesh
from robodress.errors import ConfigError


def disk(radius=0.2, rings=12):
    pts = [np.zeros(2)]
    for j in range(1, rings + 1):
        k = 6 * j
        a = 2 * np.pi * (np.arange(k) + 0.5 * (j % 2)) / k
        pts.append(radius * j / rings * np.stack([np.cos(a), np.sin(a)], axis=1))
    pts = np.vstack(pts)
    tri = Delaunay(pts).simplices
    e1, e2 = pts[tri[:, 1]] - pts[tri[:, 0]], pts[tri[:, 2]] - pts[tri[:, 0]]
    flip = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    tri[flip] = tri[flip][:, ::-1]
    return np.c_[pts, np.zeros(len(pts))], tri


@pytest.fixture(scope="module")
def sleeve():
    g = make_sleeve(n_vertices=1500)
    return g, TwoLayerMesh.from_garment(g)


def test_flat_disk_exact():
    v, f = disk()
    r = np.linalg.norm(v[:, :2], axis=1)
    for method, tol in (("fmm", 0.03), ("heat", 0.03), ("dijkstra", 0.12)):
        d = mesh_distance(v, f, [0], method)
        far = r > 0.05
        assert np.mean(np.abs(d[far] - r[far]) / r[far]) < tol, method
    (rim,) = boundary_loops(f, len(v))
    d = mesh_distance(v, f, rim, "fmm", closed_loop=True)
    np.testing.assert_allclose(d, 0.2 - r, atol=0.006)  # 3 % of the radius


def test_cylinder_exact_from_ring_and_off_axis_point():
    g = make_sleeve(n_vertices=3000)
    v = np.array(g.vertices)
    ring = g.features["armhole_target"].loop
    d = mesh_distance(v, g.faces, ring, "fmm", closed_loop=True)
    np.testing.assert_allclose(d, np.abs(v[:, 2] + 0.09), atol=1e-4)
    src = int(ring[0])
    theta = np.arctan2(v[:, 1], v[:, 0]) - np.arctan2(v[src, 1], v[src, 0])
    theta = np.abs((theta + np.pi) % (2 * np.pi) - np.pi)
    exact = np.hypot(0.06 * theta, v[:, 2] - v[src, 2])  # the unrolled cylinder
    off_axis = (exact > 0.05) & (theta > 0.3)
    errors = {}
    for method in ("fmm", "heat", "dijkstra", "bfs"):
        got = mesh_distance(v, g.faces, [src], method)
        errors[method] = np.mean(np.abs(got[off_axis] - exact[off_axis]) / exact[off_axis])
    assert errors["fmm"] < 0.03
    assert errors["heat"] < 0.03
    assert errors["dijkstra"] > 2 * errors["fmm"]
    assert errors["bfs"] > 2 * errors["fmm"]


def test_seam_cut_inside_the_sleeve(sleeve):
    g, tl = sleeve
    p = tl.rest_positions
    z, inner = p[:, 2], tl.layer == 1
    d = feature_distance(g, tl, "armhole_target", "inner")
    near_armhole = inner & (np.abs(z + 0.04) < 0.006)
    near_cuff = inner & (np.abs(z + 0.40) < 0.006)
    just_beyond = inner & (np.abs(z + 0.12) < 0.006)
    assert d[near_armhole].max() < d[near_cuff].min()
    assert d[near_armhole].max() < d[just_beyond].min()
    # the cuff side is reached only around: up to the armhole, down the outside, back in
    expected = 0.09 + 0.45 + (0.45 - 0.12)
    assert np.median(d[just_beyond]) == pytest.approx(expected, rel=0.03)
    both = feature_distance(g, tl, "armhole_target", "inner", toward=None, method="fmm")
    assert both is d  # toward defaults to the opening: same cached result
    outer_cuff = ~inner & (z < -0.44)
    outer_armhole = ~inner & (z > -0.01)
    assert d[outer_cuff].min() > d[outer_armhole].max()


def test_uncut_and_bfs_options(sleeve):
    g, tl = sleeve
    p = tl.rest_positions
    inner = tl.layer == 1
    just_beyond = inner & (np.abs(p[:, 2] + 0.12) < 0.006)
    loop = tl.vertex("inner", g.features["armhole_target"].loop)
    uncut = one_sided_distance(p, tl.faces, loop, [], "fmm")
    assert np.median(uncut[just_beyond]) == pytest.approx(0.03, abs=0.005)
    bfs = feature_distance(g, tl, "armhole_target", method="bfs")
    assert np.median(bfs[just_beyond]) > 0.8
    assert feature_distance(g, tl, "armhole_target", method="bfs") is bfs
    with pytest.raises(ConfigError, match="valid: bfs, dijkstra, fmm, heat"):
        mesh_distance(p, tl.faces, [0], "astar")


def test_boundary_source_stays_on_its_layer(sleeve):
    g, tl = sleeve
    p = tl.rest_positions
    d = feature_distance(g, tl, "armhole", "outer")
    inner = tl.layer == 1
    band = np.abs(p[:, 2] + 0.05) < 0.006
    assert np.median(d[~inner & band]) == pytest.approx(0.05, abs=0.005)
    assert np.median(d[inner & band]) == pytest.approx(0.45 + 0.40, rel=0.03)


def test_side_that_cannot_be_told(sleeve):
    g, tl = sleeve
    with pytest.raises(ConfigError, match="does not separate"):
        feature_distance(g, tl, "armhole_target", toward="armhole_target")
