"""Small vectorised helpers on triangle meshes: edges, boundaries, normals.

A mesh is ``vertices`` (n, 3) float [m] and ``faces`` (m, 3) int, counter-clockwise
when seen from the side the face normal points to.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def directed_edges(faces: IntArray) -> IntArray:
    """Every face's three directed edges (a, b), face by face. Shape (3m, 2)."""
    f = np.asarray(faces, dtype=np.int64)
    return np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)


def edge_keys(edges: IntArray, n_vertices: int) -> IntArray:
    """One int64 key per undirected edge (order of the two ends ignored). Shape (k,)."""
    e = np.sort(np.asarray(edges, dtype=np.int64), axis=1)
    return e[:, 0] * np.int64(n_vertices) + e[:, 1]


def unique_edges(faces: IntArray, n_vertices: int) -> tuple[IntArray, IntArray]:
    """Unique undirected edges and how many faces use each.

    Returns:
        edges: Shape (k, 2), each row sorted (a < b), rows sorted.
        counts: Shape (k,), number of faces sharing the edge (1 = boundary).
    """
    keys = edge_keys(directed_edges(faces), n_vertices)
    uniq, counts = np.unique(keys, return_counts=True)
    edges = np.stack([uniq // n_vertices, uniq % n_vertices], axis=1)
    return edges, counts


def boundary_edges(faces: IntArray, n_vertices: int) -> IntArray:
    """Directed boundary edges, oriented as in their single face. Shape (b, 2)."""
    d = directed_edges(faces)
    keys = edge_keys(d, n_vertices)
    uniq, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    return d[counts[inverse] == 1]


def boundary_loops(faces: IntArray, n_vertices: int) -> list[IntArray]:
    """The boundary as closed vertex loops, each following its faces' orientation.

    Assumes a manifold boundary (each boundary vertex has one outgoing boundary edge).
    """
    d = boundary_edges(faces, n_vertices)
    nxt = dict(zip(d[:, 0].tolist(), d[:, 1].tolist()))
    loops: list[IntArray] = []
    seen: set[int] = set()
    for start in d[:, 0].tolist():
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        v = nxt[start]
        while v != start and v not in seen:
            loop.append(v)
            seen.add(v)
            v = nxt.get(v, start)
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def face_normals(vertices: FloatArray, faces: IntArray) -> FloatArray:
    """Area-weighted face normals (length = 2 x area). Shape (m, 3)."""
    v = vertices[faces]
    return np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])


def vertex_normals(vertices: FloatArray, faces: IntArray) -> FloatArray:
    """Unit area-weighted vertex normals. Shape (n, 3)."""
    fn = face_normals(vertices, faces)
    n = np.zeros_like(vertices, dtype=np.float64)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0.0, length, 1.0)


def mean_edge_length(vertices: FloatArray, edges: IntArray) -> float:
    """Mean length of the given edges [m]."""
    if len(edges) == 0:
        return 0.0
    return float(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1).mean())


def loop_edges(loop: IntArray) -> IntArray:
    """The closed loop's consecutive vertex pairs, last to first included. Shape (k, 2)."""
    loop = np.asarray(loop, dtype=np.int64)
    return np.stack([loop, np.roll(loop, -1)], axis=1)


def face_components(faces: IntArray, n_vertices: int, cut_keys: IntArray) -> IntArray:
    """Label faces by connectivity across shared edges, never crossing the cut edges.

    Args:
        faces: Shape (m, 3).
        n_vertices: Number of vertices (for edge keys).
        cut_keys: Edge keys (see :func:`edge_keys`) that faces may not be joined across.

    Returns:
        Shape (m,), component label per face (labels are 0..c-1).
    """
    m = len(faces)
    keys = edge_keys(directed_edges(faces), n_vertices)
    face_of = np.repeat(np.arange(m), 3)
    keep = ~np.isin(keys, cut_keys)
    keys, face_of = keys[keep], face_of[keep]
    order = np.argsort(keys, kind="stable")
    keys, face_of = keys[order], face_of[order]
    same = keys[1:] == keys[:-1]
    a, b = face_of[:-1][same], face_of[1:][same]
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
    _, labels = connected_components(graph, directed=False)
    return labels.astype(np.int64)
