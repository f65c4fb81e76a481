import numpy as np
import pytest

from robodress.cloth import make_sleeve
from robodress.cloth.success import (
    feature_crossed,
    pierced,
    piercing_edges,
    segment_distance,
)


def circle(radius=0.06, k=24, wobble=0.0, center=(0, 0, 0)):
    a = 2 * np.pi * np.arange(k) / k
    return np.stack(
        [radius * np.cos(a), radius * np.sin(a), wobble * np.cos(2 * a)], axis=1
    ) + np.asarray(center)


def test_crossing_planar_loop():
    loop = circle()
    assert feature_crossed(loop, [0, 0, 0.1], [0, 0, -0.1])
    assert feature_crossed(loop, [0.01, 0.02, -0.1], [0.0, 0.0, 0.05])  # either direction
    assert not feature_crossed(loop, [0, 0, 0.1], [0, 0, 0.02])  # stops short
    assert not feature_crossed(loop, [0.1, 0, 0.1], [0.1, 0, -0.1])  # outside the loop
    assert not feature_crossed(loop, [0.05, 0, 0.1], [0.1, 0, -0.1])  # hits plane outside
    assert feature_crossed(loop, [0.0, 0.0, 0.1], [0.0, 0.0, 0.0])  # ends on the plane
    assert not feature_crossed(loop, [0.0, 0.0, 0.0], [0.01, 0.0, 0.0])  # lies in the plane


def test_crossing_concave_and_tilted_loops():
    # an L-shaped loop: the notch is outside
    ell = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0], [1, 2, 0], [0, 2, 0]]) * 0.05
    assert feature_crossed(ell, [0.025, 0.025, 0.1], [0.025, 0.025, -0.1])
    assert not feature_crossed(ell, [0.075, 0.075, 0.1], [0.075, 0.075, -0.1])
    # the same circle tilted 60 degrees about x and moved
    c, s = np.cos(np.pi / 3), np.sin(np.pi / 3)
    rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    loop = circle() @ rot.T + [0.3, -0.2, 1.0]
    n = rot[:, 2]
    centre = np.array([0.3, -0.2, 1.0])
    assert feature_crossed(loop, centre + 0.1 * n, centre - 0.1 * n)
    side = 0.08 * rot[:, 0]
    assert not feature_crossed(loop, centre + 0.1 * n + side, centre - 0.1 * n + side)


def test_crossing_non_planar_loop():
    saddle = circle(wobble=0.02)  # z = 0.02 cos(2 a): far from any plane
    assert feature_crossed(saddle, [0.0, 0.0, 0.1], [0.0, 0.0, -0.1])
    assert feature_crossed(saddle, [0.04, 0.0, 0.1], [0.04, 0.0, -0.1])
    assert not feature_crossed(saddle, [0.07, 0.0, 0.1], [0.07, 0.0, -0.1])
    # a loop folded over one side: the projection is still a simple outline
    folded = circle(k=32)
    folded[folded[:, 0] > 0.03, 2] += 0.03
    assert feature_crossed(folded, [0.0, 0.0, 0.2], [0.0, 0.0, -0.2])
    assert not feature_crossed(folded, [0.0, 0.0, 0.2], [0.0, 0.0, 0.1])


def test_crossing_on_a_sleeve_armhole():
    g = make_sleeve(n_vertices=500)
    arm = g.vertices[g.features["armhole"].loop]
    assert feature_crossed(arm, [0.0, 0.0, 0.15], [0.01, 0.0, -0.03])
    assert not feature_crossed(arm, [0.0, 0.0, 0.15], [0.0, 0.0, 0.03])
    assert not feature_crossed(arm, [0.1, 0.0, 0.15], [0.09, 0.0, -0.03])


def test_segment_distance_matches_sampling():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    b[:5] = a[:5]  # degenerate edges
    b[5:10] = a[5:10] + 1e-3 * rng.normal(size=(5, 3))
    c0, c1 = rng.normal(size=3), rng.normal(size=3)
    s = np.linspace(0, 1, 201)
    pa = a[:, None] + s[None, :, None] * (b - a)[:, None]
    pc = c0 + s[:, None] * (c1 - c0)
    brute = np.linalg.norm(pa[:, :, None] - pc[None, None], axis=-1).min(axis=(1, 2))
    got = segment_distance(a, b, c0, c1)
    assert (got <= brute + 1e-12).all()
    np.testing.assert_allclose(got, brute, atol=1e-2)
    parallel = segment_distance(
        np.array([[0.0, 1.0, 0.0]]), np.array([[1.0, 1.0, 0.0]]), c0 * 0, [2.0, 0, 0]
    )
    assert parallel[0] == pytest.approx(1.0)


def test_piercing_hand_made():
    capsules = [([0.0, 0.0, 0.0], [0.3, 0.0, 0.0], 0.04), ([0.3, 0, 0], [0.3, 0.3, 0], 0.05)]
    # a cloth ring wrapped around the forearm, edges ~1.3 cm, resting just outside
    a = 2 * np.pi * np.arange(24) / 24
    ring = np.stack([np.full(24, 0.1), 0.046 * np.cos(a), 0.046 * np.sin(a)], axis=1)
    edges = np.stack([np.arange(24), np.roll(np.arange(24), -1)], axis=1)
    assert not pierced(ring, edges, capsules)
    # the arm pushed through between two vertices: one edge spans the arm
    torn = ring.copy()
    torn[0] = [0.1, 0.0, 0.05]
    torn[1] = [0.1, 0.0, -0.05]
    through = piercing_edges(torn, edges, capsules)
    assert 0 in through and set(through) <= {23, 0, 1}
    assert pierced(torn, edges, capsules)
    # an edge with an end inside the capsule is penetration, not an edge running through
    inside = ring.copy()
    inside[0] = [0.1, 0.0, 0.01]
    assert 0 not in piercing_edges(inside, edges, capsules)
    # the second capsule counts too
    cross = np.array([[0.3, 0.1, 0.06], [0.3, 0.1, -0.06]])
    assert pierced(cross, [[0, 1]], capsules)
    assert not pierced(cross + [0, 0.5, 0], [[0, 1]], capsules)
