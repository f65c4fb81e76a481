"""Bidirectional RRT (RRT-Connect) in a joint space, independent of any robot.

The planner sees the space only through callables passed in: a sampler, a
batched validity test, a distance and a "valid prefix" motion check that
returns the collision-free waypoints from one configuration toward another.
Both trees grow greedily (connect-connect): each iteration one tree runs toward
a random sample as far as it is free, then the other tree runs toward the new
node; the pieces of a greedy run become tree nodes. Randomness comes only from
the ``numpy.random.Generator`` passed in, and the budget is counted in
iterations and nodes, so a seed gives the same path every time. An optional
wall-clock budget takes a ``clock`` callable (the planner reads no clock itself).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, StrEnum

import numpy as np

from robodress.errors import PlanningError

log = logging.getLogger(__name__)

Sampler = Callable[[np.random.Generator], np.ndarray]
Validity = Callable[[np.ndarray], np.ndarray]  # (N, d) -> (N,) bool
Distance = Callable[[np.ndarray, np.ndarray], np.ndarray]  # q (d,), Q (N, d) -> (N,)
ValidPrefix = Callable[[np.ndarray, np.ndarray, float], np.ndarray]  # a, b, step -> (k, d)


class PlanStatus(StrEnum):
    """Outcome of a planning query (the ``status`` of a :class:`PlanningError`)."""

    SOLVED = "solved"
    START_INVALID = "start_in_collision"
    GOAL_INVALID = "goal_in_collision"
    TIMEOUT = "timeout"
    INVALID_INPUT = "invalid_input"


class _Extend(Enum):
    TRAPPED = 0
    ADVANCED = 1
    REACHED = 2


def euclidean(q: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """L2 distance from q (shape (d,)) to each row of Q (shape (N, d))."""
    diff = Q - q
    return np.sqrt(np.einsum("nd,nd->n", diff, diff))


class _Tree:
    """A tree of configurations stored in a growing array (parent index per node)."""

    def __init__(self, root: np.ndarray, capacity: int = 256) -> None:
        self.q = np.empty((capacity, len(root)))
        self.parent = np.empty(capacity, dtype=int)
        self.q[0] = root
        self.parent[0] = -1
        self.n = 1

    def add_chain(self, start: int, points: np.ndarray) -> int:
        """Append points as a chain hanging from node ``start``; returns the last node."""
        k = len(points)
        while self.n + k > len(self.q):
            self.q = np.concatenate([self.q, np.empty_like(self.q)])
            self.parent = np.concatenate([self.parent, np.empty_like(self.parent)])
        idx = np.arange(self.n, self.n + k)
        self.q[idx] = points
        self.parent[idx] = np.concatenate([[start], idx[:-1]])
        self.n += k
        return int(idx[-1])

    def branch(self, node: int) -> np.ndarray:
        """Configurations from the root to ``node``, shape (k, d)."""
        out = []
        while node >= 0:
            out.append(node)
            node = int(self.parent[node])
        return self.q[out[::-1]]


@dataclass(frozen=True)
class RRTResult:
    """A found path and how hard it was.

    Attributes:
        path: Waypoints from start to goal [rad], shape (n, d); row 0 is the start exactly.
        nodes: Nodes in both trees when the trees met.
        iterations: Iterations used.
    """

    path: np.ndarray
    nodes: int
    iterations: int


def rrt_connect(
    start: np.ndarray,
    goal: np.ndarray,
    sample: Sampler,
    is_valid: Validity,
    valid_prefix: ValidPrefix,
    rng: np.random.Generator,
    step: float = 0.3,
    distance: Distance = euclidean,
    max_iterations: int = 5000,
    max_nodes: int = 50000,
    time_budget: float | None = None,
    clock: Callable[[], float] | None = None,
) -> RRTResult:
    """Find a collision-free path from ``start`` to ``goal``.

    Args:
        start: Start configuration, shape (d,).
        goal: Goal configuration, shape (d,).
        sample: Draws a configuration from the generator.
        is_valid: Batched validity, (N, d) -> (N,) bool.
        valid_prefix: (a, b, step) -> the free waypoints from a toward b, each piece moving
            no joint more than ``step``; ``b`` last when the whole segment is free.
        rng: The only source of randomness.
        step: Largest joint step between tree nodes [rad].
        distance: (q, Q) -> distances, for nearest-neighbour queries.
        max_iterations: Iteration budget.
        max_nodes: Node budget (both trees).
        time_budget: Wall-clock budget [s]; needs ``clock``.
        clock: Returns the time [s] (e.g. ``time.perf_counter``), read once per iteration.

    Raises:
        PlanningError: ``start_in_collision``, ``goal_in_collision``, ``timeout`` (budget spent)
            or ``invalid_input``, with the number of nodes grown.
    """
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    if start.shape != goal.shape or start.ndim != 1 or not np.all(np.isfinite([start, goal])):
        raise PlanningError(PlanStatus.INVALID_INPUT.value, "start and goal must be finite (d,)")
    if time_budget is not None and clock is None:
        raise PlanningError(PlanStatus.INVALID_INPUT.value, "a time budget needs a clock")
    ok = is_valid(np.stack([start, goal]))
    if not ok[0]:
        raise PlanningError(PlanStatus.START_INVALID.value, "the start is in collision", 0)
    if not ok[1]:
        raise PlanningError(PlanStatus.GOAL_INVALID.value, "the goal is in collision", 0)
    direct = valid_prefix(start, goal, step)
    if len(direct) and np.array_equal(direct[-1], goal):
        return RRTResult(np.stack([start, goal]), 2, 0)
    trees = [_Tree(start), _Tree(goal)]
    t_end = None if time_budget is None else clock() + time_budget  # type: ignore[misc]
    for it in range(1, max_iterations + 1):
        a, b = trees[(it + 1) % 2], trees[it % 2]
        q_rand = sample(rng)
        state, new = _connect(a, q_rand, valid_prefix, distance, step)
        if state is not _Extend.TRAPPED:
            state_b, other = _connect(b, a.q[new], valid_prefix, distance, step)
            if state_b is _Extend.REACHED:
                path = _join(trees, a, new, b, other)
                nodes = trees[0].n + trees[1].n
                log.debug("rrt_connect solved: %d iterations, %d nodes", it, nodes)
                return RRTResult(path, nodes, it)
        nodes = trees[0].n + trees[1].n
        if nodes >= max_nodes or (t_end is not None and clock() > t_end):  # type: ignore[misc]
            break
    nodes = trees[0].n + trees[1].n
    raise PlanningError(
        PlanStatus.TIMEOUT.value, f"no path within the budget ({it} iterations)", nodes
    )


def _connect(
    tree: _Tree, target: np.ndarray, valid_prefix: ValidPrefix, distance: Distance, step: float
) -> tuple[_Extend, int]:
    """Grow ``tree`` from its nearest node toward ``target`` as far as it is free."""
    near = int(np.argmin(distance(target, tree.q[: tree.n])))
    points = valid_prefix(tree.q[near], target, step)
    if len(points) == 0:
        return _Extend.TRAPPED, near
    last = tree.add_chain(near, points)
    reached = np.array_equal(points[-1], target)
    return (_Extend.REACHED if reached else _Extend.ADVANCED), last


def _join(trees: list[_Tree], a: _Tree, node_a: int, b: _Tree, node_b: int) -> np.ndarray:
    """The path start -> goal through the meeting nodes of the two trees."""
    half_a = a.branch(node_a)
    half_b = b.branch(node_b)[:-1]  # its last row equals half_a's last row
    if a is trees[0]:
        return np.concatenate([half_a, half_b[::-1]])
    return np.concatenate([half_b, half_a[::-1]])
