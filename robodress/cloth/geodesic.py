"""Geodesic distance from a feature loop, propagating from one side of it only.

The seed seeds its breadth-first search only with the feature's neighbours on the
intended side, which cuts the mesh at the feature: from the interior target ring on
the inner layer, distance spreads toward the armhole, and the cloth just beyond the
ring (toward the cuff) is reached only the long way round, through the armhole, the
outer layer and the cuff. Here the cut is made explicit: the faces on the far side
of the loop get their own copies of the loop's vertices, which are not sources, and
the distance is solved on that cut mesh (fast marching by default).

Methods (error on a tube against the exact distance, measured: fast marching
1.6-2.5 %, heat 1.4-1.7 %, edge-graph Dijkstra 16-17 %, hop-count BFS 25-36 %):
``"fmm"`` (potpourri3d fast marching, loop sources as polylines), ``"heat"``
(potpourri3d heat method), ``"dijkstra"`` (shortest paths along edges), ``"bfs"``
(the seed's hop count, times the mean edge length so it reads in metres).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import potpourri3d as pp3d
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from robodress.cloth.garment import Garment
from robodress.cloth.mesh_ops import face_components, unique_edges
from robodress.cloth.two_layer import STRIP, TwoLayerMesh, layer_id
from robodress.errors import ConfigError

Method = Literal["fmm", "heat", "dijkstra", "bfs"]
METHODS: tuple[str, ...] = ("fmm", "heat", "dijkstra", "bfs")


def mesh_distance(
    vertices: ArrayLike,
    faces: ArrayLike,
    sources: ArrayLike,
    method: Method = "fmm",
    closed_loop: bool = False,
) -> NDArray[np.float64]:
    """Distance on a triangle mesh from a set of source vertices.

    Args:
        vertices: Shape (n, 3) [m].
        faces: Shape (m, 3).
        sources: Source vertex indices. Shape (k,).
        method: One of :data:`METHODS`.
        closed_loop: Treat the sources as a closed polyline in order (fast marching
            then starts from the loop's edges, not only its vertices).

    Returns:
        Distance per vertex [m]; +inf where unreachable. Shape (n,).

    Raises:
        ConfigError: On an unknown method or no sources.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    src = np.asarray(sources, dtype=np.int64).reshape(-1)
    if method not in METHODS:
        raise ConfigError(None, "method", f"unknown geodesic method {method!r}", METHODS)
    if len(src) == 0:
        raise ConfigError(None, "sources", "no source vertex given")
    if method == "fmm":
        solver = pp3d.MeshFastMarchingDistanceSolver(v, f)
        points = np.r_[src, src[:1]] if closed_loop else src
        curves: list[list[tuple[int, list[float]]]]
        if closed_loop:
            curves = [[(int(i), []) for i in points]]
        else:
            curves = [[(int(i), [])] for i in points]
        dist = np.asarray(solver.compute_distance(curves), dtype=np.float64)
    elif method == "heat":
        solver = pp3d.MeshHeatMethodDistanceSolver(v, f)
        dist = np.asarray(solver.compute_distance_multisource(src.tolist()), dtype=np.float64)
        dist = _unreachable_to_inf(f, src, dist - dist[src].min())
    else:
        edges, _ = unique_edges(f, len(v))
        if method == "dijkstra":
            weight = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
        else:
            weight = np.ones(len(edges))
        graph = coo_matrix((weight, (edges[:, 0], edges[:, 1])), shape=(len(v), len(v)))
        dist = dijkstra(graph.tocsr(), directed=False, indices=src, min_only=True)
        if method == "bfs":
            length = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1).mean()
            dist = dist * length
    dist = np.asarray(dist, dtype=np.float64)
    dist[~np.isfinite(dist)] = np.inf  # fast marching and Dijkstra leave unreached at inf
    return dist


def one_sided_distance(
    vertices: ArrayLike,
    faces: ArrayLike,
    loop: ArrayLike,
    far_faces: ArrayLike,
    method: Method = "fmm",
) -> NDArray[np.float64]:
    """Distance from a vertex loop that spreads only away from ``far_faces``' side.

    The loop's vertices are duplicated for the far-side faces (the mesh is cut along
    the loop), so the far side is reached only around the cut.

    Args:
        vertices: Shape (n, 3) [m].
        faces: Shape (m, 3).
        loop: The source loop, in order. Shape (k,).
        far_faces: Indices of the faces touching the loop on the side that must not
            be seeded. Shape (j,).
        method: One of :data:`METHODS`.

    Returns:
        Distance per vertex [m] (0 on the loop). Shape (n,).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.array(faces, dtype=np.int64)
    loop = np.asarray(loop, dtype=np.int64)
    far = np.asarray(far_faces, dtype=np.int64)
    copy_of = np.full(len(v), -1, dtype=np.int64)
    copy_of[loop] = len(v) + np.arange(len(loop))
    sub = f[far]
    sub = np.where(copy_of[sub] >= 0, copy_of[sub], sub)
    f[far] = sub
    cut_v = np.concatenate([v, v[loop]])
    dist = mesh_distance(cut_v, f, loop, method, closed_loop=True)
    return dist[: len(v)]


def feature_distance(
    garment: Garment,
    two_layer: TwoLayerMesh,
    feature: str,
    layer: str = "inner",
    toward: str | None = None,
    method: Method = "fmm",
) -> NDArray[np.float64]:
    """Distance on the two-layer rest mesh from a feature on one layer, one-sided.

    Interior loops spread only toward ``toward`` (default: the feature's opening);
    with neither, both sides are seeded. Boundary loops spread only into the chosen
    layer, not across the rim to the other one. Results are cached on ``two_layer``.

    Args:
        garment: The garment ``two_layer`` was built from.
        two_layer: Its two-layer mesh.
        feature: Source feature name, e.g. ``"armhole_target"``.
        layer: ``"inner"`` or ``"outer"``: which copy of the loop is the source.
        toward: Feature on the side the distance spreads to (interior loops only).
        method: One of :data:`METHODS`.

    Returns:
        Distance per two-layer vertex [m]. Shape (2n,), read-only.

    Raises:
        UnknownNameError: If a feature does not exist.
        ConfigError: If the loop does not separate the garment into two sides.
    """
    key = (feature, layer, toward, method)
    cached = two_layer.cache.get(key)
    if cached is not None:
        return cached
    feat = garment.feature(feature)
    lid = layer_id(layer)
    n, m = garment.n_vertices, len(garment.faces)
    ring = feat.loop + lid * n
    if feat.kind == "boundary":
        touching = np.isin(two_layer.faces, ring).any(axis=1)
        far = np.flatnonzero(touching & (two_layer.face_layer == STRIP))
    else:
        side = toward if toward is not None else feat.opening
        far_single = (
            np.empty(0, dtype=np.int64) if side is None else _far_side(garment, feature, side)
        )
        far = far_single + lid * m
    dist = one_sided_distance(two_layer.rest_positions, two_layer.faces, ring, far, method)
    dist.setflags(write=False)
    two_layer.cache[key] = dist
    return dist


def _far_side(garment: Garment, feature: str, toward: str) -> NDArray[np.int64]:
    """Single-layer faces touching ``feature``'s loop on the side away from ``toward``.

    The loop's vertices are removed from the vertex graph; the faces touching the loop
    whose other corners fall in a component holding ``toward`` are on the near side.
    """
    loop = garment.feature(feature).loop
    target = garment.feature(toward).loop
    n = garment.n_vertices
    on_loop = np.zeros(n, dtype=bool)
    on_loop[loop] = True
    edges = garment.edges[~on_loop[garment.edges].any(axis=1)]
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    near_labels = np.zeros(label.max() + 1, dtype=bool)
    near_labels[label[target[~on_loop[target]]]] = True
    corners = garment.faces
    touching = on_loop[corners].any(axis=1)
    near = (near_labels[label[corners]] & ~on_loop[corners]).any(axis=1)
    far = np.flatnonzero(touching & ~near & ~on_loop[corners].all(axis=1))
    if not near_labels.any() or len(far) == 0:
        raise ConfigError(
            None,
            f"features.{feature}",
            f"does not separate the garment: cannot tell its side toward {toward!r}",
        )
    return far


def _unreachable_to_inf(
    f: NDArray[np.int64], src: NDArray[np.int64], dist: NDArray[np.float64]
) -> NDArray[np.float64]:
    """+inf on vertices of mesh components that hold no source (the heat method fills them)."""
    dist = np.array(dist, dtype=np.float64)
    labels = face_components(f, len(dist), np.empty(0, dtype=np.int64))
    vertex_label = np.full(len(dist), -1)
    vertex_label[f.reshape(-1)] = np.repeat(labels, 3)
    reached = np.isin(vertex_label, vertex_label[src])
    dist[~reached | ~np.isfinite(dist)] = np.inf
    return dist
