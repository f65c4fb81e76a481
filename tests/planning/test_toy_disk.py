"""RRT-Connect, the certified edge check and smoothing on a 2-D space with a disk obstacle."""

import numpy as np
import pytest
from plan_helpers import dense

from robodress.errors import PlanningError
from robodress.planning.motion import MotionChecker
from robodress.planning.rrt_connect import PlanStatus, rrt_connect
from robodress.planning.smoothing import cut_corners, path_length, reduce_vertices, shortcut


class Disks:
    """[-1, 1]^2 with disk obstacles; clearance |q - c| - r changes at most |dq|_1 per step."""

    def __init__(self, centers, radii):
        self.centers = np.atleast_2d(np.asarray(centers, float))
        self.radii = np.asarray(radii, float)
        self.lower = -np.ones(2)
        self.upper = np.ones(2)
        self.weights = np.ones((len(self.radii), 2))
        self.fixed_clearance = np.inf

    def clearances(self, Q):
        Q = np.atleast_2d(Q)
        return np.linalg.norm(Q[:, None, :] - self.centers[None], axis=2) - self.radii

    def min_clearance(self, Q):
        return self.clearances(Q).min(axis=1)


def plan(space, start, goal, seed=0, **kw):
    motion = MotionChecker(space)
    res = rrt_connect(
        np.array(start, float),
        np.array(goal, float),
        sample=lambda g: g.uniform(space.lower, space.upper),
        is_valid=motion.is_valid,
        valid_prefix=motion.valid_prefix,
        rng=np.random.default_rng(seed),
        step=0.2,
        **kw,
    )
    return res, motion


def optimal_length(d, r):
    """Shortest path between two points at distance d on opposite sides of a disk of radius r."""
    return 2 * np.sqrt(d**2 - r**2) + r * (np.pi - 2 * np.arccos(r / d))


def test_edge_check_matches_geometry():
    space = Disks([[0, 0]], [0.3])
    motion = MotionChecker(space)
    A = np.array([[-0.9, 0.0], [-0.9, 0.31], [-0.9, 0.29], [-0.5, -0.5]])
    B = np.array([[0.9, 0.0], [0.9, 0.31], [0.9, 0.29], [0.5, -0.5]])
    # Exact: a horizontal line at height h misses the disk iff |h| >= 0.3.
    assert motion.segments_valid(A, B).tolist() == [False, True, False, True]


def test_path_around_disk_is_free_and_near_optimal():
    space = Disks([[0, 0]], [0.3])
    res, motion = plan(space, [-0.9, 0], [0.9, 0])
    path = res.path
    assert np.array_equal(path[0], [-0.9, 0]) and np.array_equal(path[-1], [0.9, 0])
    assert (space.min_clearance(dense(path, 0.001)) >= 0).all()
    rng = np.random.default_rng(1)
    short = reduce_vertices(path, motion.segments_valid)
    short = shortcut(short, motion.segments_valid, rng, rounds=40)
    smooth = cut_corners(short, motion.segments_valid, rounds=5)
    best = optimal_length(0.9, 0.3)
    assert (space.min_clearance(dense(smooth, 0.001)) >= 0).all()
    assert best - 1e-9 <= path_length(smooth) <= 1.05 * best
    assert path_length(smooth) <= path_length(short) <= path_length(path) + 1e-12
    assert np.array_equal(smooth[0], path[0]) and np.array_equal(smooth[-1], path[-1])


def test_free_straight_line_is_returned_directly():
    res, _ = plan(Disks([[0, 0]], [0.3]), [-0.9, 0.5], [0.9, 0.5])
    assert res.path.shape == (2, 2) and res.iterations == 0


def test_same_seed_same_path_other_seed_other_path():
    space = Disks([[0, 0], [0.5, 0.5]], [0.3, 0.2])
    a, _ = plan(space, [-0.9, 0], [0.9, 0.2], seed=3)
    b, _ = plan(space, [-0.9, 0], [0.9, 0.2], seed=3)
    c, _ = plan(space, [-0.9, 0], [0.9, 0.2], seed=4)
    assert np.array_equal(a.path, b.path)
    assert a.path.shape != c.path.shape or not np.array_equal(a.path, c.path)


@pytest.mark.parametrize(
    ("start", "goal", "status"),
    [
        ([0.0, 0.1], [0.9, 0.0], PlanStatus.START_INVALID),
        ([-0.9, 0.0], [0.1, 0.0], PlanStatus.GOAL_INVALID),
    ],
)
def test_start_or_goal_in_collision(start, goal, status):
    with pytest.raises(PlanningError) as err:
        plan(Disks([[0, 0]], [0.3]), start, goal)
    assert err.value.status == status.value == status


def test_enclosed_goal_times_out_with_node_count():
    # A ring of disks around the goal: no path exists.
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = 0.4 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    space = Disks(ring, np.full(24, 0.08))
    with pytest.raises(PlanningError) as err:
        plan(space, [-0.9, -0.9], [0.0, 0.0], max_iterations=200)
    assert err.value.status == PlanStatus.TIMEOUT
    assert err.value.nodes > 2
    assert "nodes" in str(err.value)


def test_time_budget_needs_a_clock_and_stops():
    space = Disks(np.zeros((1, 2)), [0.95])
    with pytest.raises(PlanningError) as err:
        plan(space, [-0.99, -0.99], [0.99, 0.99], time_budget=0.01)
    assert err.value.status == PlanStatus.INVALID_INPUT
    ticks = iter(np.arange(0.0, 100.0, 0.004))
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = Disks(0.4 * np.stack([np.cos(ang), np.sin(ang)], axis=1), np.full(24, 0.08))
    with pytest.raises(PlanningError) as err:
        plan(ring, [-0.9, -0.9], [0.0, 0.0], time_budget=0.02, clock=lambda: next(ticks))
    assert err.value.status == PlanStatus.TIMEOUT
