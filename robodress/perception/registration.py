"""Non-rigid registration of the garment template to a cloth point cloud.

Each call of :meth:`TemplateRegistration.fit` starts from the previous estimate and runs

1. a coarse fit (``coarse_iterations`` rounds): the displacement lives on a few dozen
   nodes spread over the template by geodesic farthest-point sampling (translations
   blended over ``2 node_spacing``), fitted point-to-plane to the correspondences
   below, with the pins. A node moves every vertex in its reach, so a motion that one
   side's data cannot see (a tube sliding along itself) follows from the other side.
2. full-resolution rounds (``iterations``), each:

   a. correspondences both ways (scipy ``cKDTree``): every cloud point to the nearest
      estimated vertex the camera can see (not behind a nearer measurement), and every
      such vertex on a cloth pixel, or where the camera saw through it, to the nearest
      cloud point; gated by distance, Cauchy-weighted, and turned into point-to-plane
      targets (the offset along the vertex normal counts fully, the tangential part
      by ``tangential``);
   b. the edge-length local step: each edge's target is its current direction at its
      rest length (cloth bends freely but hardly stretches);
   c. one sparse linear least-squares solve for all vertices: data targets, edge
      targets, a prior to the coarse result (unobserved vertices follow their
      neighbours through the edges), limbs pulling inside vertices to their surface
      (``w_limb``), and the pins (then set exactly). An optional Laplacian smoothness
      term on the displacement (``w_smooth``) is off by default: it did not help in
      the twin and its two-ring fill triples the factorisation. Image tracks
      (``tracks``: dots on the cloth seen in the colour image, see
      :mod:`robodress.perception.markers`) pull their vertices point to point
      (``w_track``), in the coarse fit too.

The system matrix is ``K + diag(d)``: ``K`` (edges, prior) is fixed, only the data
weights ``d`` change, so it is refactorised once per round (``splu``, about 2 ms at 1000
vertices); x, y and z share it. SuperLU is used for the small dense coarse system too:
it runs no BLAS threads, which contend badly on a loaded two-core machine.

What depth cannot see is the cloth's identity along its own surface: on the twin's
sleeve the estimated surface lies within about 1 cm of the true one while vertices
slide several centimetres along it. An
as-rigid-as-possible term was tried in place of the edge term: it pulls each one-ring
back toward the rest *curvature* (a round tube), wrong for a hanging, folded sleeve.

Pure math: arrays in, arrays out.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from robodress.errors import ConfigError
from robodress.perception.segmentation import Capsule, push_out_of_capsules
from robodress.perception.visibility import CameraView, project

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RegistrationSettings:
    """Weights and gates of the registration (weights are per squared metre of residual).

    Attributes:
        iterations: Full-resolution correspondence + solve rounds per frame.
        coarse_iterations: Rounds of the coarse fit first (0 = off): the displacement
            lives on a few nodes spread over the template (translations blended by
            geodesic distance), fitted point-to-plane. Each node moves every vertex
            within reach, so a slide along the cloth that one side's data cannot see
            follows from the other side's (plain ICP crawls on such motions).
        node_spacing: Geodesic spacing of the coarse nodes on the template [m].
        w_node_smooth: Weight tying neighbouring nodes' translations together.
        w_node_prior: Weight holding each node's translation near zero.
        coarse_tangential: Point-to-point fraction in the coarse fit (keeps it definite
            along flat directions).
        w_cloud: Weight of each cloud point's pull on its nearest visible vertex.
        w_vertex: Weight of each visible vertex's pull toward its nearest cloud point.
        w_edge: Weight of each edge's length residual.
        w_smooth: Weight of the Laplacian of the displacement from the previous estimate.
        w_prior: Weight pulling every vertex toward the previous estimate.
        w_pin: Weight of a pinned (gripped) vertex's target (then set exactly).
        gate: Correspondences longer than this are ignored in the last iteration [m].
        gate_first: The gate of the first iteration [m]; the gates shrink linearly from
            it to ``gate`` (far correspondences first pull the estimate near, near ones
            then fit it).
        robust: Scale of the Cauchy weight ``1 / (1 + (d / robust)^2)`` [m].
        sag: How far the prior lets an unobserved vertex sink per frame [m] (gravity:
            cloth nobody sees hangs from what holds it; 0 = off). World z is up.
        tangential: Fraction of the tangential offset kept in a target (0 = pure
            point-to-plane, 1 = point-to-point).
        occlusion_tol: A vertex is hidden when the measured depth at its pixel is this
            much nearer than the vertex [m].
        observed_dist: A visible vertex within this of a cloud point is observed [m].
        inferred_confidence: Confidence of vertices next to observed ones (it fades
            further away); observed and pinned vertices have 1.
        clearance: Vertices end at least this far outside every capsule [m].
        w_limb: None: vertices are moved out of the capsules after the fit (hard);
            a weight: inside vertices are pulled to the surface inside the solve (soft,
            the data may disagree). The hand pushes the rim ahead of it, and the cloth it
            touches is cut out of the cloud with the robot; at 0.2 alignment often
            stopped on a crossing of the estimated rim while the hand was still outside
            the true armhole. Camera-fed sleeve dressing, seeds 0-19: 70 % at 0.2, 75 %
            at 2, 95 % at 6 (`benchmarks/README.md`).
        w_track: Weight of an image track's pull on its vertex (point to point, in
            the coarse fit too: a dot moves its whole neighbourhood along the cloth).
            Held-out seeds 100-119 with the sleeve's dots: 1.43 cm on the seen vertices
            at 5, 1.51 cm at 2 (`benchmarks/README.md`).
    """

    iterations: int = 2
    coarse_iterations: int = 4
    node_spacing: float = 0.06
    w_node_smooth: float = 2.0
    w_node_prior: float = 0.05
    coarse_tangential: float = 0.01
    w_cloud: float = 1.0
    w_vertex: float = 1.0
    w_edge: float = 10.0
    w_smooth: float = 0.0
    w_prior: float = 0.2
    w_pin: float = 1.0e4
    gate: float = 0.05
    gate_first: float = 0.15
    robust: float = 0.02
    sag: float = 0.003
    tangential: float = 0.6
    occlusion_tol: float = 0.02
    observed_dist: float = 0.012
    inferred_confidence: float = 0.5
    clearance: float = 0.003
    w_limb: float | None = 6.0
    w_track: float = 5.0

    def __post_init__(self) -> None:
        if self.iterations < 0 or self.coarse_iterations < 0:
            raise ConfigError(None, "iterations", "must be >= 0")
        if self.iterations + self.coarse_iterations < 1:
            raise ConfigError(None, "iterations", "need at least one round")
        if self.node_spacing <= 0:
            raise ConfigError(None, "node_spacing", "must be > 0 [m]")
        for name in ("w_cloud", "w_vertex", "w_edge", "w_smooth", "w_prior", "w_pin"):
            if getattr(self, name) < 0:
                raise ConfigError(None, name, "weights must be >= 0")
        if self.w_prior <= 0:
            raise ConfigError(None, "w_prior", "must be > 0 (it keeps the system definite)")
        for name in ("gate", "robust", "observed_dist"):
            if getattr(self, name) <= 0:
                raise ConfigError(None, name, "must be > 0 [m]")
        if not 0.0 <= self.tangential <= 1.0:
            raise ConfigError(None, "tangential", "must be in [0, 1]")
        if not 0.0 <= self.inferred_confidence <= 1.0:
            raise ConfigError(None, "inferred_confidence", "must be in [0, 1]")


@dataclass(frozen=True)
class RegistrationResult:
    """The fitted mesh.

    Attributes:
        vertices: Positions [m], shape (n, 3), template order.
        confidence: Per vertex in [0, 1], shape (n,): 1 observed or pinned, lower inferred.
        observed: Visible vertices within ``observed_dist`` of a cloud point, shape (n,).
        residual: Median distance of the cloud points to their nearest vertex [m]
            (nan without points).
        iterations: Rounds run.
    """

    vertices: np.ndarray
    confidence: np.ndarray
    observed: np.ndarray
    residual: float
    iterations: int


def _tracks(
    tracks: tuple[np.ndarray, np.ndarray, np.ndarray] | None, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image tracks as (ids (t,), targets (t, 3), weights (t,)), checked; empty for None."""
    if tracks is None or len(tracks[0]) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros(0)
    ids = np.asarray(tracks[0], dtype=np.int64).reshape(-1)
    pos = np.asarray(tracks[1], dtype=float).reshape(-1, 3)
    w = np.asarray(tracks[2], dtype=float).reshape(-1)
    if not len(ids) == len(pos) == len(w) or ids.min() < 0 or ids.max() >= n:
        raise ValueError(f"tracks need matching ids, targets and weights of vertices < {n}")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(w)) and np.all(w >= 0)):
        raise ValueError("track targets must be finite and weights finite and >= 0")
    return ids, pos, w


def vertex_normals(
    vertices: np.ndarray, faces: np.ndarray, face_to_vertex: sp.spmatrix
) -> np.ndarray:
    """Area-weighted unit vertex normals. Shape (n, 3)."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = face_to_vertex @ fn
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.maximum(norm, 1e-12)


def _block_diag3(M: np.ndarray) -> sp.csr_matrix:
    """A (3n, 3n) sparse block-diagonal matrix of n 3x3 blocks, shape (n, 3, 3) in."""
    n = len(M)
    rows = (3 * np.arange(n)[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
    cols = (3 * np.arange(n)[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
    return sp.csr_matrix(
        (M.reshape(-1), (rows.reshape(-1), cols.reshape(-1))), shape=(3 * n, 3 * n)
    )


def _edge_graph(vertices: np.ndarray, edges: np.ndarray) -> sp.csr_matrix:
    """Edge lengths as a symmetric sparse matrix, shape (n, n) [m]."""
    n = len(vertices)
    length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    rows, cols = np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]]
    return sp.csr_matrix((np.r_[length, length], (rows, cols)), shape=(n, n))


def node_basis(
    graph: sp.csr_matrix, spacing: float
) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray]:
    """Coarse deformation nodes on a mesh and the blending of their translations.

    Nodes are picked by farthest-point sampling in geodesic (edge-path) distance until
    every vertex is within ``spacing`` of one; vertex i moves by
    ``sum_k B[i, k] t_k`` with weights ``(1 - d_ik / (2 spacing))^2`` (normalised).

    Args:
        graph: Edge lengths as a symmetric sparse matrix, shape (n, n) [m].
        spacing: Node spacing [m].

    Returns:
        nodes: Vertex index of each node, shape (m,).
        B: Blending weights, shape (n, m), rows summing to 1.
        node_graph: Laplacian of the node neighbourhood graph (nodes within
            ``2 spacing`` of each other), shape (m, m).
    """
    nodes = [0]
    dist = [dijkstra(graph, indices=0)]
    nearest = dist[0].copy()
    while True:
        far = int(np.argmax(np.where(np.isfinite(nearest), nearest, -1.0)))
        if not np.isfinite(nearest).all():
            far = int(np.flatnonzero(~np.isfinite(nearest))[0])  # another component
        elif nearest[far] <= spacing:
            break
        nodes.append(far)
        dist.append(dijkstra(graph, indices=far))
        nearest = np.minimum(nearest, dist[-1])
    D = np.array(dist)  # (m, n)
    reach = 2.0 * spacing
    w = np.clip(1.0 - D / reach, 0.0, None) ** 2
    w /= w.sum(axis=0, keepdims=True)
    B = sp.csr_matrix(w.T)
    near = (D[:, nodes] < reach).astype(float)
    np.fill_diagonal(near, 0.0)
    node_graph = np.diag(near.sum(axis=1)) - near
    return np.array(nodes), B, node_graph


class TemplateRegistration:
    """Fits one garment template (fixed topology and vertex order) frame after frame.

    Args:
        rest_vertices: The template's rest shape [m], shape (n, 3) (any frame: only its
            edge vectors are used, up to a rotation per vertex).
        faces: Triangles, shape (m, 3).
        settings: Weights and gates (defaults: :class:`RegistrationSettings`).
    """

    def __init__(
        self,
        rest_vertices: np.ndarray,
        faces: np.ndarray,
        settings: RegistrationSettings | None = None,
    ) -> None:
        self.settings = settings or RegistrationSettings()
        rest = np.asarray(rest_vertices, dtype=float)
        self.faces = np.asarray(faces, dtype=np.int64)
        n = self.n = len(rest)
        e = np.unique(
            np.sort(
                np.r_[self.faces[:, [0, 1]], self.faces[:, [1, 2]], self.faces[:, [2, 0]]], axis=1
            ),
            axis=0,
        )
        self.edges = e
        self.rest_lengths = np.linalg.norm(rest[e[:, 0]] - rest[e[:, 1]], axis=1)
        k = len(e)
        # G x = x_i - x_j for every edge (i, j)
        G = sp.csr_matrix(
            (
                np.r_[np.ones(k), -np.ones(k)],
                (np.r_[np.arange(k), np.arange(k)], np.r_[e[:, 0], e[:, 1]]),
            ),
            shape=(k, n),
        )
        self.Gt = G.T.tocsr()
        adjacency = sp.csr_matrix(
            (np.ones(2 * k), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)
        )
        degree = np.asarray(adjacency.sum(axis=1)).reshape(-1)
        self._neighbour_mean = (sp.diags(1.0 / np.maximum(degree, 1.0)) @ adjacency).tocsr()
        L = sp.eye(n) - self._neighbour_mean  # normalised graph Laplacian
        s = self.settings
        self.LtL = (L.T @ L).tocsr()
        K = s.w_edge * (self.Gt @ G) + s.w_prior * sp.eye(n)
        if s.w_smooth > 0:  # two-ring fill: the factorisation costs about 3x more
            K = K + s.w_smooth * self.LtL
        self.K = K.tocsc()
        nf = len(self.faces)
        self.face_to_vertex = sp.csr_matrix(
            (np.ones(3 * nf), (self.faces.T.reshape(-1), np.tile(np.arange(nf), 3))), shape=(n, nf)
        )
        self.nodes, self.B, node_graph = node_basis(_edge_graph(rest, e), s.node_spacing)
        m = len(self.nodes)
        self.B3 = sp.kron(self.B, sp.eye(3), format="csr")  # (3n, 3m)
        self.B3t = self.B3.T.tocsr()
        self._node_reg = np.kron(
            (s.w_node_smooth * node_graph + s.w_node_prior * np.eye(m)), np.eye(3)
        )

    def fit(
        self,
        previous: np.ndarray,
        cloud: np.ndarray,
        view: CameraView | None = None,
        pins: tuple[np.ndarray, np.ndarray] | None = None,
        capsules: Sequence[Capsule] = (),
        tracks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> RegistrationResult:
        """Fit the template to a cloud, starting from the previous estimate.

        Args:
            previous: Previous estimate [m], shape (n, 3).
            cloud: Cloth points [m], shape (k, 3), world frame.
            view: The camera that saw the cloud (occlusion reasoning), or None to treat
                every vertex as visible.
            pins: (vertex ids (p,), world positions (p, 3) [m]) held exactly, or None.
            capsules: Limbs (p0, p1, radius) the cloth must stay outside [m].
            tracks: (vertex ids (t,), world targets (t, 3) [m], weights (t,)): where
                image tracking saw these vertices (point-to-point: the one term that
                holds the cloth's slide along its own surface), or None.

        Returns:
            The fitted vertices, confidence and observed mask.
        """
        s = self.settings
        X0 = np.asarray(previous, dtype=float)
        X = X0.copy()
        cloud = np.asarray(cloud, dtype=float).reshape(-1, 3)
        tree = cKDTree(cloud) if len(cloud) else None
        pin_ids = np.zeros(0, dtype=np.int64)
        pin_pos = np.zeros((0, 3))
        if pins is not None and len(pins[0]):
            pin_ids = np.asarray(pins[0], dtype=np.int64)
            pin_pos = np.asarray(pins[1], dtype=float).reshape(-1, 3)
            X[pin_ids] = pin_pos
        track_ids, track_pos, track_w = _tracks(tracks, self.n)
        if tree is not None:
            for _ in range(s.coarse_iterations):
                X = self._coarse_step(X, cloud, tree, view, pin_ids, pin_pos, tracks)
        X_coarse = X.copy()
        base = self.LtL @ X_coarse  # the smoothness term acts on X - X_coarse
        gates = np.linspace(max(s.gate_first, s.gate), s.gate, s.iterations)
        if s.coarse_iterations and tree is not None:
            gates = np.full(s.iterations, s.gate)
        for gate in gates:
            normals = vertex_normals(X, self.faces, self.face_to_vertex)
            d = np.zeros(self.n)  # the prior's diagonal is already in K
            rhs = s.w_prior * X_coarse
            rhs[:, 2] -= s.w_prior * s.sag
            if tree is not None:
                W, P = self._correspondences(X, cloud, tree, view, gate)
                hit = W > 0
                d[hit] += W[hit]
                rhs[hit] += W[hit, None] * self._targets(X[hit], normals[hit], P[hit])
            if len(capsules) and s.w_limb is not None:
                out = push_out_of_capsules(X, capsules, s.clearance)
                inside = np.any(out != X, axis=1)
                d[inside] += s.w_limb
                rhs[inside] += s.w_limb * out[inside]
            if len(track_ids):
                np.add.at(d, track_ids, s.w_track * track_w)
                np.add.at(rhs, track_ids, (s.w_track * track_w)[:, None] * track_pos)
            if len(pin_ids):
                d[pin_ids] += s.w_pin
                rhs[pin_ids] += s.w_pin * pin_pos
            rhs += s.w_edge * (self.Gt @ self._edge_targets(X)) + s.w_smooth * base
            A = (self.K + sp.diags(d)).tocsc()
            X = sla.splu(A, permc_spec="NATURAL").solve(rhs)
            if len(pin_ids):
                X[pin_ids] = pin_pos
        if len(capsules) and s.w_limb is None:
            free = np.ones(self.n, dtype=bool)
            free[pin_ids] = False
            X[free] = push_out_of_capsules(X[free], capsules, s.clearance)
        return self._result(X, cloud, tree, view, np.r_[pin_ids, track_ids])

    def _edge_targets(self, X: np.ndarray) -> np.ndarray:
        """Edge local step: each edge's current direction at its rest length. (k, 3)."""
        v = X[self.edges[:, 0]] - X[self.edges[:, 1]]
        length = np.linalg.norm(v, axis=1)
        return v * (self.rest_lengths / np.maximum(length, 1e-12))[:, None]

    def _correspondences(
        self,
        X: np.ndarray,
        cloud: np.ndarray,
        tree: cKDTree,
        view: CameraView | None,
        gate: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Both correspondence sets, summed per vertex.

        Returns:
            W: Total weight per vertex (0 = no correspondence), shape (n,).
            P: Weighted mean of the cloud points matched to each vertex [m], (n, 3).
        """
        s = self.settings
        W = np.zeros(self.n)
        P = np.zeros((self.n, 3))
        if view is not None:
            visible, on_cloth, free = project(X, view, s.occlusion_tol)
            pull = on_cloth | free
        else:
            visible = pull = np.ones(self.n, dtype=bool)
        ids = np.flatnonzero(visible)
        if len(ids) == 0:
            return W, P
        scale = s.robust * gate / s.gate
        # cloud -> nearest visible vertex
        dist, j = cKDTree(X[ids]).query(cloud, distance_upper_bound=gate)
        ok = np.isfinite(dist)
        vid = ids[j[ok]]
        w = s.w_cloud / (1.0 + (dist[ok] / scale) ** 2)
        np.add.at(W, vid, w)
        np.add.at(P, vid, w[:, None] * cloud[ok])
        # visible vertex on a cloth pixel, or where the camera saw through it (it cannot
        # be there) -> nearest cloud point
        ids = np.flatnonzero(pull)
        dist, j = tree.query(X[ids], distance_upper_bound=gate)
        ok = np.isfinite(dist)
        vid = ids[ok]
        w = s.w_vertex / (1.0 + (dist[ok] / scale) ** 2)
        W[vid] += w
        P[vid] += w[:, None] * cloud[j[ok]]
        hit = W > 0
        P[hit] /= W[hit, None]
        return W, P

    def _coarse_step(
        self,
        X: np.ndarray,
        cloud: np.ndarray,
        tree: cKDTree,
        view: CameraView | None,
        pin_ids: np.ndarray,
        pin_pos: np.ndarray,
        tracks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """One point-to-plane fit of the node translations; returns the moved vertices."""
        s = self.settings
        W, P = self._correspondences(X, cloud, tree, view, s.gate_first)
        normals = vertex_normals(X, self.faces, self.face_to_vertex)
        # per-vertex 3x3 weight: W (n n^T + beta I); pins: w_pin I
        M = W[:, None, None] * (
            normals[:, :, None] * normals[:, None, :] + s.coarse_tangential * np.eye(3)
        )
        r = np.where(W[:, None] > 0, P - X, 0.0)
        Mr = np.einsum("iab,ib->ia", M, r)
        track_ids, track_pos, track_w = _tracks(tracks, self.n)
        if len(track_ids):  # point-to-point: w I on the block, w (target - x) on the right
            wt = s.w_track * track_w
            np.add.at(M, track_ids, wt[:, None, None] * np.eye(3))
            np.add.at(Mr, track_ids, wt[:, None] * (track_pos - X[track_ids]))
        M[pin_ids] = s.w_pin * np.eye(3)
        Mr[pin_ids] = s.w_pin * (pin_pos - X[pin_ids])
        b = self.B3t @ Mr.reshape(-1)
        A = (self.B3t @ _block_diag3(M) @ self.B3).toarray() + self._node_reg
        c = sla.splu(sp.csc_matrix(A)).solve(b)  # SuperLU: no BLAS threads to contend
        out = X + (self.B @ c.reshape(-1, 3))
        if len(pin_ids):
            out[pin_ids] = pin_pos
        return out

    def _targets(self, x: np.ndarray, n: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Point-to-plane targets: x + (n n^T + tangential (I - n n^T)) (p - x)."""
        r = p - x
        along = np.einsum("ij,ij->i", r, n)[:, None] * n
        return x + along + self.settings.tangential * (r - along)

    def _result(
        self,
        X: np.ndarray,
        cloud: np.ndarray,
        tree: cKDTree | None,
        view: CameraView | None,
        known_ids: np.ndarray,
    ) -> RegistrationResult:
        """Confidence: 1 where observed, pinned or tracked, fading over three rings."""
        s = self.settings
        observed = np.zeros(self.n, dtype=bool)
        residual = float("nan")
        if tree is not None:
            visible = np.ones(self.n, bool)
            if view is not None:
                visible = project(X, view, s.occlusion_tol)[0]
            dist, _ = tree.query(X, distance_upper_bound=s.observed_dist)
            observed = visible & np.isfinite(dist)
            rd, _ = cKDTree(X).query(cloud)
            residual = float(np.median(rd))
        known = observed.astype(float)
        known[known_ids] = 1.0
        spread = known
        for _ in range(3):
            spread = np.maximum(spread, self._neighbour_mean @ spread)
        confidence = np.maximum(known, s.inferred_confidence * spread)
        return RegistrationResult(
            X, np.clip(confidence, 0.0, 1.0), observed, residual, s.iterations
        )
