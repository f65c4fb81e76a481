import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robodress.cloth import make_sleeve
from robodress.cloth.cubemap import pick_goal, pixel_directions, render_cubemap
from robodress.cloth.two_layer import TwoLayerMesh


def cast_rays(positions, faces, origin, dirs):
    """Brute-force first hit (Moller-Trumbore, every ray against every triangle)."""
    v0, v1, v2 = (positions[faces[:, k]] for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    s = origin - v0
    q = np.cross(s, e1)
    h = np.cross(dirs[:, None, :], e2[None])
    a = np.einsum("rtj,tj->rt", h, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.einsum("rtj,tj->rt", h, s) / a
        w = np.einsum("rj,tj->rt", dirs, q) / a
        t = np.einsum("tj,tj->t", e2, q)[None] / a
    ok = (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0) & (a != 0)
    t = np.where(ok, t, np.inf)
    tri = t.argmin(axis=1)
    rows = np.arange(len(dirs))
    depth = t[rows, tri]
    bary = np.stack([1 - u[rows, tri] - w[rows, tri], u[rows, tri], w[rows, tri]], axis=1)
    return np.where(np.isfinite(depth), tri, -1), depth, bary


@pytest.fixture(scope="module")
def tube():
    g = make_sleeve(n_vertices=300)
    return g, TwoLayerMesh.from_garment(g)


@pytest.mark.parametrize("seed", range(6))
def test_matches_brute_force_ray_casting(tube, seed):
    g, tl = tube
    rng = np.random.default_rng(seed)
    p = tl.update(g.vertices * [1.0, rng.uniform(0.5, 1.0), 1.0])  # squashed tube
    values = rng.uniform(0.0, 1.0, len(p))
    eye = rng.normal(scale=0.04, size=3) + [0.0, 0.0, rng.uniform(-0.4, 0.15)]
    rot = Rotation.random(random_state=seed).as_matrix()
    res = 12
    for cull in (True, False):
        cube = render_cubemap(p, tl.faces, values, eye, rot, res=res, cull_back_faces=cull)
        tri, depth, bary = cast_rays(p, tl.faces, eye, pixel_directions(rot, res).reshape(-1, 3))
        hit = tri >= 0
        np.testing.assert_array_equal(cube.triangle.reshape(-1), tri)
        np.testing.assert_allclose(cube.depth.reshape(-1)[hit], depth[hit], rtol=1e-9)
        expected = np.einsum("ij,ij->i", bary[hit], values[tl.faces[tri[hit]]])
        np.testing.assert_allclose(cube.value.reshape(-1)[hit], expected, atol=1e-9)
        assert np.isinf(cube.value.reshape(-1)[~hit]).all()


def test_pick_from_inside_tube_points_to_target_ring(tube):
    g, tl = tube
    n = g.n_vertices
    p = tl.rest_positions
    # value: distance along the axis to the target ring z = -0.09 on the inner layer,
    # the outer layer far away
    values = np.abs(p[:, 2] + 0.09) + np.where(tl.layer == 1, 0.0, 1.0)
    for seed in range(4):
        rot = Rotation.random(random_state=seed).as_matrix()
        pick = pick_goal(p, tl.faces, values, [0.0, 0.01, -0.02], rot)
        assert pick is not None
        assert pick.point[2] == pytest.approx(-0.09, abs=0.012)
        assert pick.value < 0.012
        assert np.linalg.norm(pick.point[:2]) == pytest.approx(0.057, abs=0.003)
        assert np.linalg.norm(pick.direction) == pytest.approx(1.0)
        to_point = pick.point - [0.0, 0.01, -0.02]
        np.testing.assert_allclose(pick.direction, to_point / np.linalg.norm(to_point), atol=1e-9)
        d = pixel_directions(rot, 32)[pick.face, pick.pixel[1], pick.pixel[0]]
        np.testing.assert_allclose(d, pick.direction, atol=1e-12)
    assert len(values) == 2 * n


def test_a_tie_tolerance_heads_into_the_target_ring_not_at_one_point_of_it(tube):
    g, tl = tube
    p = tl.rest_positions
    values = np.abs(p[:, 2] + 0.09) + np.where(tl.layer == 1, 0.0, 1.0)
    eye = np.array([0.0, 0.01, -0.02])  # inside the opening, 7 cm before the ring
    down = np.array([0.0, 0.0, -1.0])  # the sleeve's axis, into the ring's centre
    for seed in range(4):
        rot = Rotation.random(random_state=seed).as_matrix()
        nearest = pick_goal(p, tl.faces, values, eye, rot)
        mean = pick_goal(p, tl.faces, values, eye, rot, tie_tolerance=0.01)
        # The seed's pick aims at one point of the ring, about 40 degrees off the axis...
        assert np.degrees(np.arccos(nearest.direction @ down)) > 30
        # ...the near-ties' mean aims through the ring: toward its centre from 1 cm off the
        # axis is 8 degrees off it (cube pixels are not equal in solid angle: 8-13 here).
        assert np.degrees(np.arccos(mean.direction @ down)) < 15
        assert np.linalg.norm(mean.direction) == pytest.approx(1.0)
        # The picked point and its value stay the nearest pixel's.
        assert (mean.face, mean.pixel, mean.value) == (nearest.face, nearest.pixel, nearest.value)


def test_occluders_hide_cloth_and_empty_view(tube):
    g, tl = tube
    p = tl.rest_positions
    values = np.abs(p[:, 2] + 0.09)
    eye = np.array([0.0, 0.0, 0.2])  # above the armhole, looking down the sleeve
    rot = np.eye(3)
    free = pick_goal(p, tl.faces, values, eye, rot)
    assert free is not None and free.point[2] < 0.0
    plate = np.array([[[-1.0, -1.0, 0.1], [1.0, -1.0, 0.1], [0.0, 1.5, 0.1]]])
    blocked = render_cubemap(p, tl.faces, values, eye, rot, occluders=plate)
    assert np.isinf(blocked.value[5]).all()  # -z face sees only the plate
    assert (blocked.triangle[5] == len(tl.faces)).all()
    assert blocked.pick() is None
    assert render_cubemap(p, tl.faces, values, eye, rot, occluders=plate[:, ::-1]).pick() is None
    away = pick_goal(p + [5.0, 0.0, 0.0], tl.faces, np.full(len(p), np.inf), eye, rot)
    assert away is None


def test_alignment_goal_from_outside_and_inside_the_opening():
    from robodress.cloth import AlignmentGoal

    g = make_sleeve(n_vertices=500)
    goal = AlignmentGoal(g, "armhole_target")
    rot = Rotation.from_euler("x", 180, degrees=True).as_matrix()  # effector z points down
    # above the armhole: the inside of the sleeve is visible through the opening
    cube = goal.render(g.vertices, [0.0, 0.0, 0.12], rot)
    above = cube.pick()
    assert above is not None and above.direction[2] < -0.5
    tri = cube.triangle[above.face, above.pixel[1], above.pixel[0]]
    assert tri == above.triangle
    assert goal.two_layer.face_layer[tri] == 1  # inner layer
    assert above.value < 0.09
    # inside, just past the rim: the pick is on the target ring, farther down
    inside = goal.pick(g.vertices, [0.0, 0.0, -0.03], rot)
    assert inside is not None and inside.value < 0.02
    assert inside.point[2] == pytest.approx(-0.09, abs=0.015)


def test_pick_goal_equals_cubemap_pick(tube):
    g, tl = tube
    rng = np.random.default_rng(7)
    values = rng.uniform(0.0, 1.0, len(tl.rest_positions))
    for seed in range(5):
        eye = rng.normal(scale=0.03, size=3) + [0.0, 0.0, rng.uniform(-0.3, 0.2)]
        rot = Rotation.random(random_state=seed).as_matrix()
        fast = pick_goal(tl.rest_positions, tl.faces, values, eye, rot)
        full = render_cubemap(tl.rest_positions, tl.faces, values, eye, rot).pick()
        assert (fast.face, fast.pixel, fast.value) == (full.face, full.pixel, full.value)
        assert fast.triangle == full.triangle >= 0
        np.testing.assert_allclose(fast.point, full.point, atol=1e-12)


def test_axis_aligned_plate_degenerate_edges():
    # a flat grid seen straight on: edge functions with zero slope and pixel centres on
    # shared edges; a linear value field makes either triangle of a tie give the same value
    xs, ys = np.meshgrid(np.linspace(-0.3, 0.3, 7), np.linspace(-0.3, 0.3, 7))
    v = np.stack([xs.ravel(), ys.ravel(), np.full(49, -0.1)], axis=1)
    f = []
    for j in range(6):
        for i in range(6):
            a = 7 * j + i
            f += [[a, a + 1, a + 8], [a, a + 8, a + 7]]
    f = np.array(f)
    values = v[:, 0] + 2.0 * v[:, 1]
    dirs = pixel_directions(np.eye(3), 8).reshape(-1, 3)
    # exact coverage: the ray meets z = -0.1 inside the plate
    t = np.where(dirs[:, 2] < 0, -0.1 / np.where(dirs[:, 2] < 0, dirs[:, 2], -1.0), np.inf)
    pts = dirs * t[:, None]
    inside = (np.abs(pts[:, 0]) <= 0.3) & (np.abs(pts[:, 1]) <= 0.3) & np.isfinite(t)
    for cull in (False, True):
        cube = render_cubemap(v, f, values, [0.0, 0.0, 0.0], np.eye(3), res=8, cull_back_faces=cull)
        hit = cube.triangle.reshape(-1) >= 0
        np.testing.assert_array_equal(hit, inside)
        np.testing.assert_allclose(cube.depth.reshape(-1)[hit], t[hit], rtol=1e-12)
        np.testing.assert_allclose(
            cube.value.reshape(-1)[hit], pts[hit, 0] + 2 * pts[hit, 1], atol=1e-12
        )
